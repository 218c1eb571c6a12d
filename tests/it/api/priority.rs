//! Evolve jobs run at a lower OS priority than request handling: the nice value of every thread of
//! the real binary, read from `/proc/<pid>/task/*/stat` while a job runs (Linux only).

#![cfg(target_os = "linux")]

use std::time::Duration;

use rustix::process::Signal;

use crate::api::helpers::snapshot_dir;
use crate::api::process::spawn_serve;
use crate::api::shutdown::start_long_job;

/// (thread name, nice value) of every thread of process `pid`.
fn thread_nice_values(pid: i32) -> Vec<(String, i32)> {
    let mut threads = Vec::new();
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return threads;
    };
    for task in tasks.filter_map(Result::ok) {
        // a thread may end between the listing and the read: skip it
        let Ok(stat) = std::fs::read_to_string(task.path().join("stat")) else {
            continue;
        };
        // "tid (comm) state ppid …": the name is inside the outermost parentheses, and the nice
        // value is field 19, the 17th after the name
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        let name = stat[open + 1..close].to_owned();
        let nice = stat[close + 1..]
            .split_whitespace()
            .nth(16)
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no nice field in {stat:?}"));
        threads.push((name, nice));
    }
    threads
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn evolve_threads_run_at_a_lower_os_priority_than_request_threads() {
    let mut server = spawn_serve(snapshot_dir(), &["--job-nice", "7"]).await;
    start_long_job(&server).await;
    // a generate answered on the blocking pool, so request threads of both kinds exist
    let target = crate::api::shutdown::shipped_target();
    let answer = server
        .client
        .post(server.url("/generate"))
        .json(&serde_json::json!({ "target": target }))
        .send()
        .await
        .expect("generate");
    assert_eq!(answer.status(), 200);

    // the evolution's own threads start once generation 0 is costed: poll for them
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    let threads = loop {
        let threads = thread_nice_values(server.pid);
        if threads.iter().any(|(name, _)| name.starts_with("evolve-")) {
            break threads;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "no evolve thread within 60 s: {threads:?}\nlog:\n{}",
            server.logs()
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let of = |prefix: &str| -> Vec<i32> {
        threads
            .iter()
            .filter(|(name, _)| name.starts_with(prefix))
            .map(|(_, nice)| *nice)
            .collect()
    };
    // relative to the process's own nice value, in case the tests themselves run niced
    let base = of("evomotion");
    assert_eq!(base.len(), 1, "one main thread: {threads:?}");
    let base = base[0];
    let http = of("http-worker");
    let workers = of("job-worker-");
    let evolve = of("evolve-");
    assert!(!http.is_empty(), "{threads:?}");
    assert!(
        http.iter().all(|&n| n == base),
        "request threads keep the process's priority: {threads:?}"
    );
    assert_eq!(
        workers,
        vec![base.max(7)],
        "the one job worker runs at --job-nice 7: {threads:?}"
    );
    assert!(
        !evolve.is_empty() && evolve.iter().all(|&n| n == 19),
        "evolution threads run at the lowest priority, nice 19: {threads:?}"
    );

    server.signal(Signal::TERM);
    let status = server.wait_exit(Duration::from_secs(15)).await;
    assert!(status.success(), "{status:?}");
}
