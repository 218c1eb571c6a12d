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
