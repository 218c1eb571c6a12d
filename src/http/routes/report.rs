//! `GET /snapshots/{id}/report` (JSON) and `GET /snapshots/{id}/report/plots/{name}` (SVG): the
//! report of one snapshot ([`crate::report::snapshot_report`]) over a validation grid, from the
//! report cache ([`crate::http::reports`]: single-flight, under the compute admission, queue
//! bounded with 429).

use std::sync::Arc;

use axum::extract::{Query, State};
use axum::http::{HeaderValue, StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};
use serde_json::json;

use crate::http::json::Path;
use crate::http::problem::{Problem, types};
use crate::http::state::AppState;
use crate::report::single::MAX_GRID;
use crate::report::{PLOT_NAMES, ReportError, VALIDATION_GRID};
use crate::snapshot::Snapshot;
use crate::snapshot::store::StoreError;

/// Media type of the plots.
pub const SVG: &str = "image/svg+xml";

impl From<ReportError> for Problem {
    fn from(e: ReportError) -> Self {
        match &e {
            ReportError::Grid { parameter, .. } => grid_problem(parameter, e.to_string()),
            ReportError::Generate { .. } | ReportError::Empty { .. } => Problem::new(
                types::GENERATION_FAILED,
                "Generation failed",
                StatusCode::UNPROCESSABLE_ENTITY,
                format!(
                    "the report of this snapshot cannot be made: {}",
                    crate::telemetry::error_chain(&e)
                ),
            ),
            ReportError::Robot { .. }
            | ReportError::Reference { .. }
            | ReportError::Plot { .. }
            | ReportError::Evaluate { .. }
            | ReportError::Io { .. } => Problem::internal(&e),
        }
    }
}

fn grid_problem(parameter: &str, detail: String) -> Problem {
    Problem::new(
        types::INVALID_REQUEST,
        "Invalid request",
        StatusCode::BAD_REQUEST,
        detail,
    )
    .with_extension("parameter", json!(parameter))
}

/// A query parameter that cannot be used.
#[derive(Debug)]
struct BadQuery {
    parameter: String,
    detail: String,
}

impl From<BadQuery> for Problem {
    fn from(e: BadQuery) -> Self {
        grid_problem(&e.parameter, e.detail)
    }
}

/// The grid from the query: `nx`, `ny`, `nz`, each 1 to [`MAX_GRID`], defaults
/// [`VALIDATION_GRID`]; anything else is a 400 naming the parameter.
fn grid_of(uri: &Uri) -> Result<[usize; 3], BadQuery> {
    let bad = |parameter: &str, detail: String| BadQuery {
        parameter: parameter.to_owned(),
        detail,
    };
    let pairs = Query::<Vec<(String, String)>>::try_from_uri(uri)
        .map_err(|e| bad("query", format!("the query string is not usable: {e}")))?
        .0;
    let mut grid = VALIDATION_GRID;
    let mut seen = [false; 3];
    for (key, value) in pairs {
        let Some(axis) = ["nx", "ny", "nz"].iter().position(|k| *k == key) else {
            return Err(bad(
                &key,
                format!("unknown query parameter `{key}`; this route takes nx, ny and nz"),
            ));
        };
        if seen[axis] {
            return Err(bad(&key, format!("{key} is given more than once")));
        }
        seen[axis] = true;
        grid[axis] = value
            .parse::<usize>()
            .ok()
            .filter(|n| (1..=MAX_GRID).contains(n))
            .ok_or_else(|| {
                bad(
                    &key,
                    format!(
                        "{key} must be a whole number from 1 to {MAX_GRID} (cells of the \
                         validation grid along that axis), got `{value}`"
                    ),
                )
            })?;
    }
    Ok(grid)
}

/// The stored snapshot `id`, or why there is none.
fn stored(state: &AppState, id: String) -> Result<Arc<Snapshot>, StoreError> {
    state
        .serving
        .get(&id)
        .map(|e| e.snapshot)
        .ok_or(StoreError::NotFound { id })
}

/// The report of one snapshot: its structure row over a validation grid (`nx`, `ny`, `nz`), its
/// evolution history, its similarity to the general structure, and the URLs of its plots.
pub async fn snapshots_report(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    uri: Uri,
) -> Result<Response, Problem> {
    let grid = grid_of(&uri)?;
    let snapshot = stored(&state, id)?;
    let computed = state.reports.get(&state.compute, snapshot, grid).await?;
    let mut response = computed.json.clone().into_response();
    response.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/json"),
    );
    Ok(response)
}

/// One plot of a snapshot's report, as SVG; an unknown name is a 404 listing the plots.
pub async fn snapshots_report_plot(
    State(state): State<Arc<AppState>>,
    Path((id, name)): Path<(String, String)>,
    uri: Uri,
) -> Result<Response, Problem> {
    let grid = grid_of(&uri)?;
    let snapshot = stored(&state, id)?;
    if !PLOT_NAMES.contains(&name.as_str()) {
        return Err(Problem::not_found(format!(
            "no plot `{name}`; the plots are {}",
            PLOT_NAMES.join(", ")
        ))
        .with_extension("plots", json!(PLOT_NAMES)));
    }
    let computed = state.reports.get(&state.compute, snapshot, grid).await?;
    let plot = computed
        .plots
        .iter()
        .find(|p| p.name == name)
        .ok_or_else(|| Problem::not_found(format!("the report has no plot `{name}`")))?;
    let mut response = plot.svg.clone().into_response();
    response
        .headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static(SVG));
    Ok(response)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uri(q: &str) -> Uri {
        format!("/snapshots/x/report{q}").parse().unwrap()
    }

    #[test]
    fn the_grid_defaults_and_bad_parameters_are_named() {
        assert_eq!(grid_of(&uri("")).unwrap(), VALIDATION_GRID);
        assert_eq!(
            grid_of(&uri("?ny=1&nx=2")).unwrap(),
            [2, 1, VALIDATION_GRID[2]]
        );
        for (q, name) in [
            ("?nx=0", "nx"),
            ("?ny=9", "ny"),
            ("?nz=abc", "nz"),
            ("?nz=-1", "nz"),
            ("?nx=1&nx=2", "nx"),
            ("?grid=2", "grid"),
        ] {
            let p = Problem::from(grid_of(&uri(q)).unwrap_err());
            assert_eq!(p.status, StatusCode::BAD_REQUEST, "{q}");
            assert_eq!(p.extensions["parameter"], name, "{q}");
            assert!(p.detail.contains(name), "{q}: {}", p.detail);
        }
    }
}
