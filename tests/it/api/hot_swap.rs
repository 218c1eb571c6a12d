//! Hot swap every 100 ms under 4 concurrent clients: no failed and no torn answer.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use evomotion::database::StructureSpec;
use evomotion::generate::{GenerateRequest, generate};
use evomotion::snapshot::Snapshot;
use serde_json::{Value, json};

use crate::api::generate::covered_target;
use crate::api::helpers::spawn_app;

/// The default snapshot restructured to `spec` under a new id (same robot, other primitives).
pub fn variant(base: &Snapshot, id: &str, spec: &str) -> Snapshot {
    let spec: StructureSpec = spec.parse().expect("structure spec");
    let database = base.database().restructure(spec).expect("restructure");
    base.derive(
        Some(id.to_owned()),
        format!("{} as {spec}", base.id()),
        database,
        None,
    )
    .expect("derived snapshot")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn swapping_every_100_ms_under_4_clients_fails_and_tears_nothing() {
    let app = Arc::new(spawn_app().await);
    let a = app.state.serving.active().unwrap();
    let b = variant(&a, "swap-b", "type1");
    let upload = app.upload_snapshot(b.to_json_bytes()).await;
    assert_eq!(upload.status, 201, "{upload:#?}");
    let b = app.state.serving.get("swap-b").unwrap().snapshot;

    // the exact answer each snapshot gives to each request
    let requests: Vec<Value> = (0..3)
        .map(|i| json!({ "target": covered_target(&app, i * 7 + 1), "rate_hz": 20.0 }))
        .collect();
    let expected: Vec<[Value; 2]> = requests
        .iter()
        .map(|r| {
            let r: GenerateRequest = serde_json::from_value(r.clone()).unwrap();
            [&a, &b].map(|s| serde_json::to_value(generate(s, &r).unwrap()).unwrap())
        })
        .collect();
    assert!(
        expected.iter().any(|[x, y]| x["points"] != y["points"]),
        "the two snapshots must answer differently for the test to see a torn answer"
    );
    let expected = Arc::new(expected);
    let requests = Arc::new(requests);

    let base: &'static str = Box::leak(a.id().to_string().into_boxed_str());
    let swaps = Arc::new(AtomicUsize::new(0));
    let swapper = {
        let app = Arc::clone(&app);
        let swaps = Arc::clone(&swaps);
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(100));
            for i in 0..8 {
                tick.tick().await;
                let id = if i % 2 == 0 { "swap-b" } else { base };
                let r = app
                    .client
                    .post(app.url(&format!("/snapshots/{id}/activate")))
                    .send()
                    .await
                    .unwrap();
                assert_eq!(r.status(), 200);
                swaps.fetch_add(1, Ordering::SeqCst);
            }
        })
    };
    let clients: Vec<_> = (0..4)
        .map(|c| {
            let app = Arc::clone(&app);
            let swaps = Arc::clone(&swaps);
            let requests = Arc::clone(&requests);
            let expected = Arc::clone(&expected);
            tokio::spawn(async move {
                let mut seen = [0usize; 2];
                let mut n = 0usize;
                while swaps.load(Ordering::SeqCst) < 8 {
                    let i = (c + n) % requests.len();
                    n += 1;
                    let answer = app
                        .send(app.client.post(app.url("/generate")).json(&requests[i]))
                        .await;
                    assert_eq!(
                        answer.status, 200,
                        "failed answer during swaps: {answer:#?}"
                    );
                    let which = match answer.body["snapshot"]["id"].as_str() {
                        Some("swap-b") => 1,
                        Some(id) if id == base => 0,
                        other => panic!("answer from unknown snapshot {other:?}"),
                    };
                    assert!(
                        answer.body == expected[i][which],
                        "torn answer: labelled {:?} but its content is not that snapshot's",
                        answer.body["snapshot"]
                    );
                    seen[which] += 1;
                }
                seen
            })
        })
        .collect();
    tokio::time::timeout(Duration::from_secs(120), swapper)
        .await
        .expect("swaps finish")
        .expect("swapper");
    let mut total = [0usize; 2];
    for c in clients {
        let seen = c.await.expect("client");
        total[0] += seen[0];
        total[1] += seen[1];
    }
    assert!(
        total[0] > 0 && total[1] > 0,
        "both snapshots answered: {total:?}"
    );
}
