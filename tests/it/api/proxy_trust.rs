//! The shipped `deploy/haproxy/haproxy.cfg` in front of a replica that has no
//! admin token, and a client on another address: a network namespace this test makes itself (a
//! veth pair whose two 10.x addresses exist only on that pair), removed when the test ends. HAProxy
//! connects to the replica from 127.0.0.1 and adds `X-Forwarded-For`, so the replica must refuse
//! the LAN client's admin requests (403) although their peer is loopback; an operator on the host
//! talking to the replica directly is still admitted.
//!
//! Needs root, `ip` (iproute2; `scripts/test.sh` installs it) and `haproxy`; where one is missing
//! the test prints why and passes without running.

use std::io::{Read as _, Write as _};
use std::net::{Ipv4Addr, SocketAddr};
use std::os::fd::AsFd as _;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use serde_json::Value;

use crate::api::haproxy::{free_addr, haproxy_binary, start_shipped_haproxy, wait_for_status};
use crate::api::helpers::{base_id, snapshot_dir};
use crate::api::process::spawn_serve;

/// `ip` on the `PATH` or in `/usr/sbin` / `/sbin`.
fn ip_binary() -> Option<std::path::PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain([
            std::path::PathBuf::from("/usr/sbin"),
            std::path::PathBuf::from("/sbin"),
        ])
        .map(|dir| dir.join("ip"))
        .find(|candidate| candidate.is_file())
}

/// A network namespace with one end of a veth pair in it (`client`), the other end on this host
/// (`host`); both deleted when dropped.
struct Namespace {
    ip: std::path::PathBuf,
    name: String,
    host_link: String,
    host: Ipv4Addr,
    client: Ipv4Addr,
}

impl Namespace {
    /// Creates it, or gives why not.
    fn create(ip: &Path) -> Result<Namespace, String> {
        let pid = std::process::id();
        // a /30 of 10.213.0.0/16 per test process; the addresses exist only on this veth pair
        let block = (pid % 16_000) * 4;
        let (b3, b4) = ((block / 256) as u8, (block % 256) as u8);
        let host = Ipv4Addr::new(10, 213, b3, b4 + 1);
        let client = Ipv4Addr::new(10, 213, b3, b4 + 2);
        let ns = Namespace {
            ip: ip.to_path_buf(),
            name: format!("evomotion-t{pid}"),
            host_link: format!("evoh{pid}"),
            host,
            client,
        };
        let peer = format!("evon{pid}");
        let steps: Vec<Vec<String>> = vec![
            vec!["netns".into(), "add".into(), ns.name.clone()],
            vec![
                "link".into(),
                "add".into(),
                ns.host_link.clone(),
                "type".into(),
                "veth".into(),
                "peer".into(),
                "name".into(),
                peer.clone(),
            ],
            vec![
                "link".into(),
                "set".into(),
                peer.clone(),
                "netns".into(),
                ns.name.clone(),
            ],
            vec![
                "addr".into(),
                "add".into(),
                format!("{host}/30"),
                "dev".into(),
                ns.host_link.clone(),
            ],
            vec![
                "link".into(),
                "set".into(),
                ns.host_link.clone(),
                "up".into(),
            ],
            vec![
                "-n".into(),
                ns.name.clone(),
                "addr".into(),
                "add".into(),
                format!("{client}/30"),
                "dev".into(),
                peer.clone(),
            ],
            vec![
                "-n".into(),
                ns.name.clone(),
                "link".into(),
                "set".into(),
                peer,
                "up".into(),
            ],
        ];
        for step in steps {
            let out = Command::new(&ns.ip)
                .args(&step)
                .output()
                .map_err(|e| format!("cannot run ip: {e}"))?;
            if !out.status.success() {
                return Err(format!(
                    "`ip {}` failed: {}",
                    step.join(" "),
                    String::from_utf8_lossy(&out.stderr).trim()
                ));
            }
        }
        Ok(ns)
    }

    /// Sends `request` to `to` from inside the namespace (a new thread moved into it, which ends
    /// with the request) and reads the answer to the end (the request asks the server to close).
    fn send(&self, to: SocketAddr, request: String) -> std::io::Result<String> {
        let path = format!("/var/run/netns/{}", self.name);
        std::thread::spawn(move || {
            let file = std::fs::File::open(&path)?;
            rustix::thread::move_into_link_name_space(
                file.as_fd(),
                Some(rustix::thread::LinkNameSpaceType::Network),
            )?;
            let mut stream = std::net::TcpStream::connect_timeout(&to, Duration::from_secs(10))?;
            stream.set_read_timeout(Some(Duration::from_secs(30)))?;
            stream.write_all(request.as_bytes())?;
            let mut answer = Vec::new();
            stream.read_to_end(&mut answer)?;
            Ok(String::from_utf8_lossy(&answer).into_owned())
        })
        .join()
        .expect("the namespace client thread")
    }
}

impl Drop for Namespace {
    fn drop(&mut self) {
        // deleting the namespace destroys its veth end and with it the pair
        let _ = Command::new(&self.ip)
            .args(["netns", "del", &self.name])
            .stderr(Stdio::null())
            .status();
        let _ = Command::new(&self.ip)
            .args(["link", "del", &self.host_link])
            .stderr(Stdio::null())
            .status();
    }
}

/// A raw HTTP/1.1 request that closes the connection after its answer.
fn request(method: &str, path: &str, extra: &str) -> String {
    format!(
        "{method} {path} HTTP/1.1\r\nHost: evomotion\r\nContent-Type: application/json\r\n\
         Content-Length: 2\r\nConnection: close\r\n{extra}\r\n{{}}"
    )
}

/// Status and JSON body of a raw answer.
fn parse(answer: &str) -> (u16, Value) {
    let status = answer
        .split(' ')
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("not an HTTP answer: {answer:?}"));
    let body = answer.split_once("\r\n\r\n").map_or("", |(_, b)| b);
    (status, serde_json::from_str(body).unwrap_or(Value::Null))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn through_the_shipped_haproxy_a_client_on_another_address_is_not_admin() {
    if !rustix::process::geteuid().is_root() {
        eprintln!("skipped: making a network namespace needs root");
        return;
    }
    let Some(ip) = ip_binary() else {
        eprintln!("skipped: no `ip` binary (scripts/test.sh installs Debian's iproute2)");
        return;
    };
    let Some(haproxy) = haproxy_binary() else {
        eprintln!("skipped: no haproxy binary (scripts/test.sh installs Debian's haproxy)");
        return;
    };
    let ns = match Namespace::create(&ip) {
        Ok(ns) => ns,
        Err(why) => {
            eprintln!("skipped: no network namespace could be made: {why}");
            return;
        }
    };

    // the replica: the directory store, no token, a second snapshot to activate
    let dir = snapshot_dir();
    let base = evomotion::snapshot::Snapshot::load(&crate::api::helpers::default_snapshot_path())
        .expect("shipped snapshot");
    let other = crate::api::hot_swap::variant(&base, "trust-b", "type1");
    std::fs::write(dir.path().join("trust-b.json"), other.to_json_bytes()).expect("write");
    let replica = spawn_serve(dir, &[]).await;
    let replica_addr = replica.addr.to_string();

    // HAProxy on the host's end of the veth pair, the shipped file as it is
    let lb = {
        let probe = std::net::TcpListener::bind((ns.host, 0)).expect("bind the veth address");
        probe.local_addr().expect("local addr")
    };
    let stats = free_addr();
    let lb_text = lb.to_string();
    let (mut proxy, proxy_log) = start_shipped_haproxy(
        &haproxy,
        &lb_text,
        &stats,
        [&replica_addr, &replica_addr, &replica_addr],
    );
    let client = reqwest::Client::builder()
        .no_proxy()
        .timeout(Duration::from_secs(30))
        .build()
        .expect("client");
    wait_for_status(&client, &stats, "replica1", Duration::from_secs(30), |s| {
        s == "UP"
    })
    .await;

    let from_namespace = |method: &'static str, path: &'static str, extra: &'static str| {
        let ns = &ns;
        let request = request(method, path, extra);
        async move {
            let answer = tokio::task::block_in_place(|| ns.send(lb, request))
                .unwrap_or_else(|e| panic!("{method} {path} from the namespace: {e}"));
            parse(&answer)
        }
    };

    // the client reaches the service through HAProxy
    let (status, ready) = from_namespace("GET", "/readyz", "").await;
    assert_eq!(status, 200, "{ready}");
    assert_eq!(ready["snapshot"]["id"], base_id().as_str());

    // and is refused every admin route, with or without a forwarding header of its own
    for (method, path, extra) in [
        ("POST", "/snapshots/trust-b/activate", ""),
        (
            "POST",
            "/snapshots/trust-b/activate",
            "X-Forwarded-For: 127.0.0.1\r\n",
        ),
        ("POST", "/snapshots", ""),
        ("POST", "/evolve", ""),
        ("DELETE", "/jobs/nope", ""),
    ] {
        let (status, body) = from_namespace(method, path, extra).await;
        assert_eq!(
            status,
            403,
            "{method} {path} from {} through HAProxy: {body}\nHAProxy log:\n{}",
            ns.client,
            proxy_log.lock().unwrap().join("\n")
        );
        assert_eq!(body["type"], "urn:evomotion:problem:forbidden", "{body}");
        assert!(
            body["detail"].as_str().unwrap_or("").contains("proxy"),
            "{body}"
        );
    }
    // the client's address is the namespace's, not loopback (HAProxy's log names it)
    let log = proxy_log.lock().unwrap().join("\n");
    assert!(
        log.contains(&format!("{}:", ns.client)),
        "HAProxy saw the client at {}:\n{log}",
        ns.client
    );
    // nothing changed
    let (status, ready) = from_namespace("GET", "/readyz", "").await;
    assert_eq!(status, 200);
    assert_eq!(ready["snapshot"]["id"], base_id().as_str(), "{ready}");

    // an operator on the host talking to the replica directly is admitted, as before
    let response = replica
        .client
        .post(replica.url("/snapshots/trust-b/activate"))
        .json(&serde_json::json!({}))
        .send()
        .await
        .expect("activate");
    assert_eq!(response.status(), 200);
    let (_, ready) = from_namespace("GET", "/readyz", "").await;
    assert_eq!(ready["snapshot"]["id"], "trust-b");
    assert!(
        proxy.try_wait().expect("haproxy status").is_none(),
        "HAProxy still runs"
    );
}
