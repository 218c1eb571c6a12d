//! The admin guard on every admin route (the loopback-only decision without a token is unit-tested
//! in `src/http/auth.rs`, since a test client is always on loopback).

use serde_json::json;

use crate::api::helpers::{snapshot_dir, spawn_app, spawn_app_in};

const TOKEN: &str = "test-admin-token-0123456789";

/// (method, template, path, body) of every admin route.
fn admin_routes() -> Vec<(&'static str, &'static str, String, serde_json::Value)> {
    let activate = format!("/snapshots/{}/activate", crate::api::helpers::base_id());
    vec![
        (
            "POST",
            "/evolve",
            "/evolve".into(),
            json!({ "generations": 0 }),
        ),
        ("DELETE", "/jobs/{id}", "/jobs/nope".into(), json!(null)),
        ("POST", "/snapshots", "/snapshots".into(), json!({})),
        ("POST", "/snapshots/{id}/activate", activate, json!({})),
    ]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_a_token_every_admin_route_needs_it() {
    let app = spawn_app_in(snapshot_dir(), |c| {
        c.admin_token = evomotion::config::AdminToken::new(TOKEN);
    })
    .await;
    for (method, template, path, body) in admin_routes() {
        let m = reqwest::Method::from_bytes(method.as_bytes()).unwrap();
        let request = || app.client.request(m.clone(), app.url(&path)).json(&body);
        let none = app.checked(method, template, request()).await;
        assert_eq!(none.status, 401, "{method} {path}: {none:#?}");
        assert_eq!(none.body["type"], "urn:evomotion:problem:unauthorized");
        assert!(
            none.headers["www-authenticate"]
                .to_str()
                .unwrap()
                .starts_with("Bearer")
        );
        let wrong = app
            .checked(
                method,
                template,
                request().bearer_auth("test-admin-token-0123456780"),
            )
            .await;
        assert_eq!(wrong.status, 401, "{method} {path}: {wrong:#?}");
        let right = app
            .checked(method, template, request().bearer_auth(TOKEN))
            .await;
        assert!(
            right.status != 401 && right.status != 403,
            "{method} {path} with the token: {right:#?}"
        );
    }
    // the answers past the guard are the routes' own
    let activate = app
        .send(
            app.client
                .post(app.url(&format!(
                    "/snapshots/{}/activate",
                    crate::api::helpers::base_id()
                )))
                .bearer_auth(TOKEN),
        )
        .await;
    assert_eq!(activate.status, 200);
    // reading needs no token
    assert_eq!(app.get("/snapshots", "/snapshots").await.status, 200);
    assert_eq!(app.get("/jobs", "/jobs").await.status, 200);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_a_token_loopback_clients_are_admitted() {
    let app = spawn_app().await;
    for (method, template, path, body) in admin_routes() {
        let m = reqwest::Method::from_bytes(method.as_bytes()).unwrap();
        let answer = app
            .checked(
                method,
                template,
                app.client.request(m, app.url(&path)).json(&body),
            )
            .await;
        assert!(
            answer.status != 401 && answer.status != 403,
            "{method} {path}: {answer:#?}"
        );
    }
}

/// Behind a proxy on the same host every request comes from loopback; a request that
/// carries a forwarding header is never admitted as a loopback client, whatever the header says.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_a_token_a_loopback_request_with_a_forwarding_header_is_refused() {
    let app = spawn_app().await;
    let history = || async {
        app.get("/snapshots/active/history", "/snapshots/active/history")
            .await
            .body["activations"]
            .clone()
    };
    let before = history().await;
    let headers = [
        ("x-forwarded-for", "10.0.0.7"),
        ("x-forwarded-for", "127.0.0.1"),
        ("forwarded", "for=127.0.0.1"),
        ("X-Forwarded-For", ""),
    ];
    for (method, template, path, body) in admin_routes() {
        let m = reqwest::Method::from_bytes(method.as_bytes()).unwrap();
        for (name, value) in headers {
            let answer = app
                .checked(
                    method,
                    template,
                    app.client
                        .request(m.clone(), app.url(&path))
                        .header(name, value)
                        .json(&body),
                )
                .await;
            assert_eq!(answer.status, 403, "{method} {path} {name}: {answer:#?}");
            assert_eq!(answer.body["type"], "urn:evomotion:problem:forbidden");
            let detail = answer.body["detail"].as_str().unwrap_or("");
            assert!(
                detail.contains("proxy") && detail.contains("EVOMOTION_ADMIN_TOKEN"),
                "the detail says why and what to do: {detail}"
            );
        }
    }
    // nothing was activated by the refused requests, and the same activation without the header
    // is admitted (the loopback rule for an operator on the host stands)
    assert_eq!(history().await, before);
    let activate = format!("/snapshots/{}/activate", crate::api::helpers::base_id());
    let answer = app
        .send(app.client.post(app.url(&activate)).json(&json!({})))
        .await;
    assert_eq!(answer.status, 200, "{answer:#?}");
}

/// A fleet's replicas sit behind a load balancer, so `serve --store postgres://…`
/// without a token refuses to start, saying why, before it connects anywhere.
#[test]
fn a_fleet_replica_without_a_token_refuses_to_start() {
    let dir = tempfile::tempdir().unwrap();
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_evomotion"))
        .args(["serve", "--addr", "127.0.0.1:0", "--snapshot-dir"])
        .arg(dir.path())
        // nobody listens on port 1: had it tried to connect, the error would be another one
        .args(["--store", "postgres://evomotion@127.0.0.1:1/evomotion"])
        .env_remove(evomotion::config::AdminToken::ENV)
        .env_remove("EVOMOTION_STORE")
        .output()
        .expect("run evomotion serve");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "it must not start: {stderr}");
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("needs an admin token") && stderr.contains("EVOMOTION_ADMIN_TOKEN"),
        "{stderr}"
    );
}
