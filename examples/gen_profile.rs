//! profiling only
use evomotion::generate::{GenerateRequest, generate};
use evomotion::snapshot::Snapshot;
fn main() {
    let s = Snapshot::load(std::path::Path::new("/work/main/db_snapshots/default.json")).unwrap();
    let reqs: Vec<GenerateRequest> = s
        .database
        .primitives()
        .iter()
        .map(|p| {
            let c = p.condition;
            let mut r = GenerateRequest::to_target([c[0] + 0.02, c[1] - 0.02, c[2] + 0.01]);
            r.duration = Some(1.0);
            r.rate_hz = Some(100.0);
            r
        })
        .filter(|r| generate(&s, r).is_ok())
        .collect();
    let n: usize = std::env::args()
        .nth(1)
        .map(|a| a.parse().unwrap())
        .unwrap_or(2000);
    let t = std::time::Instant::now();
    let mut acc = 0.0;
    for i in 0..n {
        let r = generate(&s, &reqs[i % reqs.len()]).unwrap();
        acc += r.measures.torque_cost;
    }
    eprintln!(
        "{} reqs, {:.1} us/req, {acc}",
        n,
        t.elapsed().as_secs_f64() * 1e6 / n as f64
    );
}
