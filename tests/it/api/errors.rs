//! Malformed and out-of-range requests: every one a documented 4xx problem, the server healthy after.

use serde_json::json;

use crate::api::generate::covered_target;
use crate::api::helpers::spawn_app;

struct Case {
    what: &'static str,
    method: &'static str,
    template: &'static str,
    path: &'static str,
    content_type: Option<&'static str>,
    body: Vec<u8>,
    status: u16,
    kind: &'static str,
}

fn json_case(
    what: &'static str,
    template: &'static str,
    path: &'static str,
    body: serde_json::Value,
    status: u16,
    kind: &'static str,
) -> Case {
    Case {
        what,
        method: "POST",
        template,
        path,
        content_type: Some("application/json"),
        body: serde_json::to_vec(&body).unwrap(),
        status,
        kind,
    }
}

/// Joints of the robot the app's active snapshot is for.
fn active_joint_count(app: &crate::api::helpers::TestApp) -> usize {
    app.state
        .serving
        .active()
        .unwrap()
        .robot()
        .joint_names
        .len()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_and_out_of_range_requests_are_4xx_problems() {
    let app = spawn_app().await;
    let t = covered_target(&app, 0);
    let nv = active_joint_count(&app);
    let invalid = "urn:evomotion:problem:invalid-request";
    let g = "/generate";
    let mut cases = vec![
        Case {
            what: "not JSON",
            method: "POST",
            template: g,
            path: g,
            content_type: Some("application/json"),
            body: b"{\"target\": [0.3, ".to_vec(),
            status: 400,
            kind: "urn:evomotion:problem:malformed-body",
        },
        Case {
            what: "wrong media type",
            method: "POST",
            template: g,
            path: g,
            content_type: Some("text/plain"),
            body: br#"{"target":[0.3,0.0,0.0]}"#.to_vec(),
            status: 415,
            kind: "urn:evomotion:problem:unsupported-media-type",
        },
        Case {
            what: "no media type",
            method: "POST",
            template: g,
            path: g,
            content_type: None,
            body: br#"{"target":[0.3,0.0,0.0]}"#.to_vec(),
            status: 415,
            kind: "urn:evomotion:problem:unsupported-media-type",
        },
        Case {
            what: "body over 1 MiB",
            method: "POST",
            template: g,
            path: g,
            content_type: Some("application/json"),
            body: format!(
                "{{\"target\":[0.3,0.0,0.0],\"pad\":\"{}\"}}",
                "x".repeat(1 << 20)
            )
            .into_bytes(),
            status: 413,
            kind: "urn:evomotion:problem:body-too-large",
        },
        Case {
            what: "number out of range",
            method: "POST",
            template: g,
            path: g,
            content_type: Some("application/json"),
            body: br#"{"target":[1e999,0.0,0.0]}"#.to_vec(),
            status: 400,
            kind: "urn:evomotion:problem:malformed-body",
        },
        json_case("missing target", g, g, json!({}), 422, invalid),
        json_case(
            "short target",
            g,
            g,
            json!({"target": [0.3, 0.1]}),
            422,
            invalid,
        ),
        json_case(
            "target not numbers",
            g,
            g,
            json!({"target": "here"}),
            422,
            invalid,
        ),
        json_case(
            "unknown field",
            g,
            g,
            json!({"target": t, "colour": "red"}),
            422,
            invalid,
        ),
        json_case(
            "duration too short",
            g,
            g,
            json!({"target": t, "duration": 0.01}),
            422,
            invalid,
        ),
        json_case(
            "duration too long",
            g,
            g,
            json!({"target": t, "duration": 100.0}),
            422,
            invalid,
        ),
        json_case(
            "negative duration",
            g,
            g,
            json!({"target": t, "duration": -1.0}),
            422,
            invalid,
        ),
        json_case(
            "rate zero",
            g,
            g,
            json!({"target": t, "rate_hz": 0.0}),
            422,
            invalid,
        ),
        json_case(
            "rate too high",
            g,
            g,
            json!({"target": t, "rate_hz": 1.0e6}),
            422,
            invalid,
        ),
        json_case(
            "hand band of zero",
            g,
            g,
            json!({"target": t, "optimize": true, "max_path_deviation_mm": 0.0}),
            422,
            invalid,
        ),
        json_case(
            "start of the wrong length",
            g,
            g,
            json!({"target": t, "start": {"positions": [0.0]}}),
            422,
            invalid,
        ),
        json_case(
            "start outside the joint limits",
            g,
            g,
            json!({"target": t, "start": {"positions": vec![100.0; nv]}}),
            422,
            invalid,
        ),
        json_case(
            "end velocities of the wrong length",
            g,
            g,
            json!({"target": t, "end_velocities": [0.0, 0.0]}),
            422,
            invalid,
        ),
        json_case(
            "unreachable target",
            g,
            g,
            json!({"target": [5.0, 5.0, 5.0]}),
            422,
            "urn:evomotion:problem:generation-failed",
        ),
        json_case(
            "empty batch",
            "/generate/batch",
            "/generate/batch",
            json!({"requests": []}),
            422,
            invalid,
        ),
        json_case(
            "batch without requests",
            "/generate/batch",
            "/generate/batch",
            json!({"items": []}),
            422,
            invalid,
        ),
        json_case(
            "zero generations",
            "/evolve",
            "/evolve",
            json!({"generations": 0}),
            422,
            invalid,
        ),
        json_case(
            "too many generations",
            "/evolve",
            "/evolve",
            json!({"generations": 100000}),
            422,
            invalid,
        ),
        json_case(
            "unknown structure",
            "/evolve",
            "/evolve",
            json!({"structure": "pyramid:9"}),
            422,
            invalid,
        ),
        json_case(
            "negative tolerance",
            "/evolve",
            "/evolve",
            json!({"tolerance": -0.5}),
            422,
            invalid,
        ),
        json_case(
            "unknown evolve field",
            "/evolve",
            "/evolve",
            json!({"speed": 1}),
            422,
            invalid,
        ),
        json_case(
            "evolve from a missing snapshot",
            "/evolve",
            "/evolve",
            json!({"from": "nope"}),
            404,
            "urn:evomotion:problem:not-found",
        ),
        json_case(
            "upload of something else",
            "/snapshots",
            "/snapshots",
            json!({"hello": "world"}),
            422,
            "urn:evomotion:problem:invalid-snapshot",
        ),
        json_case(
            "activate a missing snapshot",
            "/snapshots/{id}/activate",
            "/snapshots/nope/activate",
            json!({}),
            404,
            "urn:evomotion:problem:not-found",
        ),
    ];
    for (method, template, path) in [
        ("GET", "/jobs/{id}", "/jobs/nope"),
        ("DELETE", "/jobs/{id}", "/jobs/nope"),
        ("GET", "/jobs/{id}/events", "/jobs/nope/events"),
        ("GET", "/snapshots/{id}", "/snapshots/nope"),
    ] {
        cases.push(Case {
            what: "unknown id",
            method,
            template,
            path,
            content_type: None,
            body: Vec::new(),
            status: 404,
            kind: "urn:evomotion:problem:not-found",
        });
    }
    // a snapshot file altered after it was written: refused, nothing stored
    let mut tampered: serde_json::Value = serde_json::from_slice(
        &std::fs::read(crate::api::helpers::default_snapshot_path()).unwrap(),
    )
    .unwrap();
    tampered["id"] = json!("tampered");
    cases.push(json_case(
        "upload with a wrong checksum",
        "/snapshots",
        "/snapshots",
        tampered,
        422,
        "urn:evomotion:problem:invalid-snapshot",
    ));

    for case in &cases {
        let method = reqwest::Method::from_bytes(case.method.as_bytes()).unwrap();
        let mut request = app
            .client
            .request(method, app.url(case.path))
            .body(case.body.clone());
        if let Some(ct) = case.content_type {
            request = request.header("content-type", ct);
        }
        let answer = app.checked(case.method, case.template, request).await;
        assert_eq!(answer.status, case.status, "{}: {answer:#?}", case.what);
        assert_eq!(answer.body["type"], case.kind, "{}: {answer:#?}", case.what);
    }

    // nothing was stored, and the server still answers
    assert!(app.state.serving.get("tampered").is_none());
    assert!(!app.dir().join("tampered.json").exists());
    assert_eq!(app.get("/healthz", "/healthz").await.status, 200);
    let ok = app
        .post("/generate", "/generate", &json!({"target": t}))
        .await;
    assert_eq!(ok.status, 200, "{ok:#?}");
    assert!(
        app.state.plane.jobs().await.expect("the jobs").is_empty(),
        "no refused request made a job"
    );
}

/// A snapshot file that repeats a key (at the top or deep inside) is refused 422
/// naming the key and where, as `POST /generate` refuses a repeated key; nothing is stored.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_uploaded_snapshot_that_repeats_a_key_is_refused_naming_it() {
    let app = crate::api::helpers::spawn_app().await;
    let text = std::fs::read_to_string(crate::api::helpers::default_snapshot_path()).unwrap();
    let top = format!("{{\"id\": \"dup-top\", {}", &text[1..]);
    let at = text.find("\"primitives\"").expect("primitives");
    let first = at + text[at..].find('{').expect("a primitive");
    let nested = format!("{}\"cost\": 1.0, {}", &text[..=first], &text[first + 1..]);
    for (body, key, place) in [(top, "id", ""), (nested, "cost", "primitives[0]")] {
        let answer = app.upload_snapshot(body).await;
        assert_eq!(answer.status, 422, "{answer:#?}");
        assert_eq!(
            answer.body["type"],
            "urn:evomotion:problem:invalid-snapshot"
        );
        let detail = answer.body["detail"].as_str().unwrap_or("");
        assert!(
            detail.contains(&format!("`{key}` appears twice")) && detail.contains(place),
            "{detail}"
        );
    }
    let listed = app.get("/snapshots", "/snapshots").await;
    assert_eq!(listed.body["snapshots"].as_array().map(Vec::len), Some(1));
}

/// `start` is an object, `{"positions": [...]}` (velocities optional): a bare array of positions,
/// the common mistake, is refused saying so, on `POST /generate` and in a batch; the object is
/// answered.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bare_array_for_start_is_refused_saying_start_is_an_object() {
    let app = spawn_app().await;
    let t = covered_target(&app, 0);
    let joints = active_joint_count(&app);
    let zeros = vec![0.0; joints];
    let refused = app
        .post(
            "/generate",
            "/generate",
            &json!({"target": t, "start": zeros}),
        )
        .await;
    assert_eq!(refused.status, 422, "{refused:#?}");
    assert_eq!(
        refused.body["type"],
        "urn:evomotion:problem:invalid-request"
    );
    let detail = refused.body["detail"].as_str().unwrap();
    assert!(
        detail.starts_with(
            "the body does not fit this route: start: expected an object {\"positions\": [...]} \
             with an optional \"velocities\": [...]"
        ),
        "{detail}"
    );
    assert!(!detail.contains("expected a sequence"), "{detail}");

    let batch = app
        .post(
            "/generate/batch",
            "/generate/batch",
            &json!({"requests": [{"target": t}, {"target": t, "start": zeros}]}),
        )
        .await;
    assert_eq!(batch.status, 422, "{batch:#?}");
    let detail = batch.body["detail"].as_str().unwrap();
    assert!(
        detail.starts_with("requests[1] does not fit the generate request: expected an object"),
        "{detail}"
    );

    let answered = app
        .post(
            "/generate",
            "/generate",
            &json!({"target": t, "start": {"positions": zeros}}),
        )
        .await;
    assert_eq!(answered.status, 200, "{answered:#?}");
}
