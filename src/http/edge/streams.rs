//! Event streams: open `GET /jobs/{id}/events` streams counted in all and per job.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use super::overloaded;
use crate::http::problem::Problem;

/// Open event streams, in all and per job.
#[derive(Debug)]
pub struct StreamCaps {
    total: usize,
    per_job: usize,
    open: Mutex<(usize, HashMap<String, usize>)>,
}

/// An admitted event stream; dropping it frees its place.
#[derive(Debug)]
pub struct StreamPermit {
    caps: Arc<StreamCaps>,
    job: String,
}

impl StreamCaps {
    /// Caps of `total` streams and `per_job` on one job.
    pub fn new(total: usize, per_job: usize) -> Self {
        Self {
            total,
            per_job,
            open: Mutex::new((0, HashMap::new())),
        }
    }

    /// Admits one more stream on `job`.
    ///
    /// # Errors
    /// A 503 problem with `Retry-After` naming the cap that is reached.
    #[allow(
        clippy::result_large_err,
        reason = "the Problem is the HTTP answer itself, built once per refusal"
    )]
    pub fn admit(self: &Arc<Self>, job: &str) -> Result<StreamPermit, Problem> {
        let mut open = self.open.lock().unwrap_or_else(|e| e.into_inner());
        if open.0 >= self.total {
            return Err(overloaded(format!(
                "{} event streams are open, the most this service holds \
                 (--max-event-streams); poll GET /jobs/{{id}} or retry later",
                self.total
            ))
            .with_extension("max_event_streams", serde_json::json!(self.total)));
        }
        let on_job = open.1.get(job).copied().unwrap_or(0);
        if on_job >= self.per_job {
            return Err(overloaded(format!(
                "{} event streams are open on this job, the most one job may have \
                 (--max-event-streams-per-job); poll GET /jobs/{{id}} or retry later",
                self.per_job
            ))
            .with_extension("max_event_streams_per_job", serde_json::json!(self.per_job)));
        }
        open.0 += 1;
        *open.1.entry(job.to_owned()).or_insert(0) += 1;
        Ok(StreamPermit {
            caps: Arc::clone(self),
            job: job.to_owned(),
        })
    }

    /// Streams open now.
    pub fn open(&self) -> usize {
        self.open.lock().unwrap_or_else(|e| e.into_inner()).0
    }
}

impl Drop for StreamPermit {
    fn drop(&mut self) {
        let mut open = self.caps.open.lock().unwrap_or_else(|e| e.into_inner());
        open.0 = open.0.saturating_sub(1);
        if let Some(n) = open.1.get_mut(&self.job) {
            *n -= 1;
            if *n == 0 {
                open.1.remove(&self.job);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use axum::http::StatusCode;

    use super::*;

    #[test]
    fn stream_caps_count_in_all_and_per_job_and_free_on_drop() {
        let caps = Arc::new(StreamCaps::new(3, 2));
        let a1 = caps.admit("a").unwrap();
        let _a2 = caps.admit("a").unwrap();
        let refused = caps.admit("a").unwrap_err();
        assert_eq!(refused.status, StatusCode::SERVICE_UNAVAILABLE);
        assert!(refused.detail.contains("--max-event-streams-per-job"));
        let _b1 = caps.admit("b").unwrap();
        let refused = caps.admit("c").unwrap_err();
        assert!(
            refused.detail.contains("--max-event-streams)"),
            "{}",
            refused.detail
        );
        drop(a1);
        assert_eq!(caps.open(), 2);
        caps.admit("c").expect("a place was freed");
    }
}
