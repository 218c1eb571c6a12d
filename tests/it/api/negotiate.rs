//! Content negotiation of motion answers: JSON by default (the bytes of
//! `GenerateResponse::to_json`, untouched), CBOR with packed float64 sample arrays on
//! `Accept: application/cbor`, zstd or gzip on `Accept-Encoding`, 406 problems when nothing the
//! request accepts can be answered.

use std::io::Read as _;

use evomotion::generate::{CBOR_TAG_F64_LE, GenerateRequest, generate};
use reqwest::header::{ACCEPT, ACCEPT_ENCODING, CONTENT_ENCODING, CONTENT_TYPE, VARY};
use serde_json::{Value, json};

use crate::api::generate::covered_target;
use crate::api::helpers::{TestApp, spawn_app};

/// A raw answer: status, headers and the bytes as they came (no decoding).
struct Raw {
    status: u16,
    headers: reqwest::header::HeaderMap,
    bytes: Vec<u8>,
}

impl Raw {
    fn header(&self, name: reqwest::header::HeaderName) -> &str {
        self.headers
            .get(name)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
    }

    /// Every `Vary` value, joined.
    fn vary(&self) -> String {
        self.headers
            .get_all(VARY)
            .iter()
            .filter_map(|v| v.to_str().ok())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

async fn post_raw(app: &TestApp, path: &str, body: &Value, headers: &[(&str, &str)]) -> Raw {
    let mut request = app.client.post(app.url(path)).json(body);
    for (name, value) in headers {
        request = request.header(*name, *value);
    }
    let response = request.send().await.expect("request sent");
    Raw {
        status: response.status().as_u16(),
        headers: response.headers().clone(),
        bytes: response.bytes().await.expect("body read").to_vec(),
    }
}

/// The answer of the library itself, as JSON bytes.
fn in_process_json(app: &TestApp, request: &Value) -> Vec<u8> {
    let active = app.state.serving.active().expect("active snapshot");
    let request: GenerateRequest = serde_json::from_value(request.clone()).unwrap();
    generate(&active, &request)
        .expect("in-process generation")
        .to_json()
        .unwrap()
}

/// A CBOR value as the JSON value it stands for: each tag-86 typed array becomes the array of its
/// numbers. Panics on anything a JSON answer cannot hold (another tag, a byte string outside tag
/// 86), and counts the typed arrays.
fn cbor_to_json(value: ciborium::Value, typed: &mut usize) -> Value {
    use ciborium::Value as C;
    match value {
        C::Null => Value::Null,
        C::Bool(b) => Value::Bool(b),
        C::Integer(i) => {
            let i = i128::from(i);
            if i >= 0 {
                json!(u64::try_from(i).unwrap())
            } else {
                json!(i64::try_from(i).unwrap())
            }
        }
        C::Float(f) => json!(f),
        C::Text(s) => Value::String(s),
        C::Array(items) => {
            Value::Array(items.into_iter().map(|v| cbor_to_json(v, typed)).collect())
        }
        C::Map(entries) => Value::Object(
            entries
                .into_iter()
                .map(|(k, v)| {
                    let key = k.into_text().expect("text keys");
                    (key, cbor_to_json(v, typed))
                })
                .collect(),
        ),
        C::Tag(tag, inner) => {
            assert_eq!(tag, CBOR_TAG_F64_LE, "only tag 86 is used");
            let bytes = inner.into_bytes().expect("tag 86 holds a byte string");
            assert_eq!(bytes.len() % 8, 0, "whole float64 numbers");
            *typed += 1;
            Value::Array(
                bytes
                    .chunks_exact(8)
                    .map(|c| json!(f64::from_le_bytes(c.try_into().unwrap())))
                    .collect(),
            )
        }
        other => panic!("a CBOR answer holds no {other:?}"),
    }
}

fn decode_cbor(bytes: &[u8]) -> (Value, usize) {
    let value: ciborium::Value = ciborium::from_reader(bytes).expect("well-formed CBOR");
    let mut typed = 0;
    let json = cbor_to_json(value, &mut typed);
    (json, typed)
}

fn one_second_at_100_hz(app: &TestApp) -> Value {
    json!({ "target": covered_target(app, 0), "duration": 1.0, "rate_hz": 100.0 })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn json_is_the_untouched_default_whatever_the_request_allows_besides() {
    let app = spawn_app().await;
    let request = one_second_at_100_hz(&app);
    let expected = in_process_json(&app, &request);
    for headers in [
        &[][..],
        &[("accept", "*/*")],
        &[("accept", "application/json")],
        &[("accept", "application/json, application/cbor;q=0.5")],
        &[("accept-encoding", "identity")],
        &[("accept-encoding", "br")],
    ] {
        let answer = post_raw(&app, "/generate", &request, headers).await;
        assert_eq!(answer.status, 200, "{headers:?}");
        assert_eq!(answer.header(CONTENT_TYPE), "application/json");
        assert!(
            answer.headers.get(CONTENT_ENCODING).is_none(),
            "{headers:?}"
        );
        assert!(answer.vary().contains("accept"), "{headers:?}");
        assert_eq!(
            answer.bytes, expected,
            "{headers:?}: the JSON bytes are the library's, unchanged"
        );
        assert_eq!(
            answer.header(reqwest::header::CONTENT_LENGTH),
            expected.len().to_string(),
            "an answer not coded keeps its length"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cbor_is_the_json_document_with_packed_float64_sample_arrays_and_fits_its_size_targets() {
    let app = spawn_app().await;
    let request = one_second_at_100_hz(&app);
    let json_bytes = in_process_json(&app, &request);
    let json_value: Value = serde_json::from_slice(&json_bytes).unwrap();
    let answer = post_raw(
        &app,
        "/generate",
        &request,
        &[("accept", "application/cbor")],
    )
    .await;
    assert_eq!(answer.status, 200);
    assert_eq!(answer.header(CONTENT_TYPE), "application/cbor");
    assert!(answer.vary().split(", ").any(|v| v == "accept"));
    let (decoded, typed) = decode_cbor(&answer.bytes);
    // every number equal as an f64 (serde_json compares them so), every string and length too
    assert_eq!(decoded, json_value);
    let points = json_value["points"].as_array().unwrap();
    assert_eq!(points.len(), 101);
    assert_eq!(typed, 4 * points.len(), "four typed arrays a point");
    // the typed arrays are raw little-endian float64: the first point's positions, byte for byte
    let nv = json_value["joint_names"].as_array().unwrap().len();
    let first: Vec<u8> = points[0]["positions"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|v| v.as_f64().unwrap().to_le_bytes())
        .collect();
    assert_eq!(first.len(), 8 * nv);
    let prefix = [&[0xd8, 86][..], &[0x58, (8 * nv) as u8][..], &first].concat();
    assert!(
        answer
            .bytes
            .windows(prefix.len())
            .any(|w| w == prefix.as_slice()),
        "tag 86 over a byte string of the first positions"
    );
    // the size targets for the 1 s, 100 Hz answer
    assert!(
        answer.bytes.len() <= 32_000,
        "CBOR {} bytes, JSON {}",
        answer.bytes.len(),
        json_bytes.len()
    );

    let zstd_answer = post_raw(
        &app,
        "/generate",
        &request,
        &[("accept", "application/cbor"), ("accept-encoding", "zstd")],
    )
    .await;
    assert_eq!(zstd_answer.status, 200);
    assert_eq!(zstd_answer.header(CONTENT_ENCODING), "zstd");
    assert_eq!(zstd_answer.header(CONTENT_TYPE), "application/cbor");
    assert!(zstd_answer.vary().contains("accept-encoding"));
    assert!(
        zstd_answer.bytes.len() <= 24_000,
        "CBOR+zstd {} bytes",
        zstd_answer.bytes.len()
    );
    let unpacked = zstd::decode_all(zstd_answer.bytes.as_slice()).expect("zstd frame");
    assert_eq!(unpacked, answer.bytes, "zstd holds the CBOR answer exactly");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn accept_encoding_codes_answers_in_zstd_or_gzip_and_the_bytes_come_back_exactly() {
    let app = spawn_app().await;
    let request = one_second_at_100_hz(&app);
    let expected = in_process_json(&app, &request);
    let cases = [
        ("zstd, gzip", "zstd"),
        ("gzip, zstd;q=0.5", "gzip"),
        ("gzip", "gzip"),
        ("identity;q=0, zstd", "zstd"),
        ("*", "zstd"),
    ];
    for (accept_encoding, coding) in cases {
        let answer = post_raw(
            &app,
            "/generate",
            &request,
            &[("accept-encoding", accept_encoding)],
        )
        .await;
        assert_eq!(answer.status, 200, "{accept_encoding}");
        assert_eq!(answer.header(CONTENT_ENCODING), coding, "{accept_encoding}");
        assert_eq!(answer.header(CONTENT_TYPE), "application/json");
        let vary = answer.vary();
        assert!(vary.split(", ").any(|v| v == "accept"), "{vary}");
        assert!(vary.contains("accept-encoding"), "{vary}");
        let unpacked = match coding {
            "zstd" => zstd::decode_all(answer.bytes.as_slice()).expect("zstd frame"),
            _ => {
                let mut out = Vec::new();
                flate2::read::GzDecoder::new(answer.bytes.as_slice())
                    .read_to_end(&mut out)
                    .expect("gzip stream");
                out
            }
        };
        assert_eq!(unpacked, expected, "{accept_encoding}: the JSON, exactly");
        assert!(
            answer.bytes.len() * 2 < expected.len(),
            "{accept_encoding}: {} bytes of {}",
            answer.bytes.len(),
            expected.len()
        );
    }
    // other routes are coded too (the metrics text), event streams and tiny bodies not
    let metrics = app
        .client
        .get(app.url("/metrics"))
        .header(ACCEPT_ENCODING, "gzip")
        .send()
        .await
        .unwrap();
    assert_eq!(metrics.headers()[CONTENT_ENCODING], "gzip");
}

/// The motion answers are coded by their handler, every other route by tower-http's compression
/// layer: for the same `Accept-Encoding` both choose the same coding (the `/metrics` text is coded
/// by the layer).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn motion_answers_choose_their_coding_as_the_compression_layer_does() {
    let app = spawn_app().await;
    let request = json!({ "target": covered_target(&app, 0), "rate_hz": 50.0 });
    let batch = json!({ "requests": [request, request] });
    let identity = post_raw(&app, "/generate", &request, &[]).await;
    let identity_batch = post_raw(&app, "/generate/batch", &batch, &[]).await;
    assert_eq!(identity.header(CONTENT_ENCODING), "");
    assert_eq!(identity_batch.status, 200);
    let cases = [
        "zstd, gzip",
        "gzip, zstd",
        "gzip;q=1, zstd;q=0.999",
        "gzip;q=0.5, zstd;q=0.5",
        "GZIP",
        "x-gzip",
        "zstd;q=0, gzip;q=0.1",
        "zstd;q=0",
        "br, deflate",
        "*",
        "*;q=0.5, gzip",
        "*;q=0, gzip;q=0.2",
        "identity, zstd;q=0.5",
        "zstd;q=bad, gzip",
        "zstd; q=1",
        "zstd;Q=0.7, gzip;q=0.6",
        "gzip;q=1.",
        "identity",
        "",
    ];
    for accept_encoding in cases {
        let layer = app
            .client
            .get(app.url("/metrics"))
            .header(ACCEPT_ENCODING, accept_encoding)
            .send()
            .await
            .unwrap();
        let layer_coding = layer
            .headers()
            .get(CONTENT_ENCODING)
            .map_or("", |v| v.to_str().unwrap())
            .to_owned();
        for (path, body, plain) in [
            ("/generate", &request, &identity),
            ("/generate/batch", &batch, &identity_batch),
        ] {
            let answer = post_raw(&app, path, body, &[("accept-encoding", accept_encoding)]).await;
            assert_eq!(answer.status, 200, "{path} `{accept_encoding}`");
            assert_eq!(
                answer.header(CONTENT_ENCODING),
                layer_coding,
                "{path} `{accept_encoding}`: the handler and the layer disagree"
            );
            let unpacked = match answer.header(CONTENT_ENCODING) {
                "zstd" => zstd::decode_all(answer.bytes.as_slice()).expect("zstd frame"),
                "gzip" => {
                    let mut out = Vec::new();
                    flate2::read::GzDecoder::new(answer.bytes.as_slice())
                        .read_to_end(&mut out)
                        .expect("gzip stream");
                    out
                }
                _ => answer.bytes.clone(),
            };
            assert_eq!(unpacked, plain.bytes, "{path} `{accept_encoding}`");
            if !layer_coding.is_empty() {
                // coded in one piece: its length is known and sent
                assert_eq!(
                    answer.header(reqwest::header::CONTENT_LENGTH),
                    answer.bytes.len().to_string(),
                    "{path} `{accept_encoding}`"
                );
                assert_eq!(answer.vary(), "accept, accept-encoding", "{path}");
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nothing_acceptable_is_a_406_problem() {
    let app = spawn_app().await;
    let request = json!({ "target": covered_target(&app, 0), "rate_hz": 20.0 });
    let batch = json!({ "requests": [request] });
    for (template, body) in [("/generate", &request), ("/generate/batch", &batch)] {
        for accept in ["text/html", "application/xml, text/*;q=0.5", "*/*;q=0"] {
            let answer = app
                .checked(
                    "POST",
                    template,
                    app.client
                        .post(app.url(template))
                        .json(body)
                        .header(ACCEPT, accept),
                )
                .await;
            assert_eq!(answer.status, 406, "{template} {accept}: {answer:#?}");
            assert_eq!(answer.body["type"], "urn:evomotion:problem:not-acceptable");
            assert_eq!(
                answer.body["available"],
                json!(["application/json", "application/cbor"])
            );
            let detail = answer.body["detail"].as_str().unwrap();
            assert!(
                detail.contains(accept) && detail.contains("Accept: application/cbor"),
                "{detail}"
            );
        }
        // the form is checked before the body: a bad body with a bad Accept is the 406
        let answer = post_raw(
            &app,
            template,
            &json!({"nonsense": 1}),
            &[("accept", "text/html")],
        )
        .await;
        assert_eq!(answer.status, 406);
    }
    // no coding acceptable, on any route: 406 problem, not the route's answer with a 406 status
    for accept_encoding in ["identity;q=0", "*;q=0", "br;q=1, identity;q=0"] {
        for path in ["/generate", "/healthz"] {
            let mut req = if path == "/generate" {
                app.client.post(app.url(path)).json(&request)
            } else {
                app.client.get(app.url(path))
            };
            req = req.header(ACCEPT_ENCODING, accept_encoding);
            let response = req.send().await.unwrap();
            assert_eq!(response.status(), 406, "{path} {accept_encoding}");
            assert_eq!(response.headers()[CONTENT_TYPE], "application/problem+json");
            assert!(response.headers().get(CONTENT_ENCODING).is_none());
            let problem: Value = response.json().await.unwrap();
            assert_eq!(problem["type"], "urn:evomotion:problem:not-acceptable");
            assert_eq!(problem["status"], 406);
            assert_eq!(
                problem["available_encodings"],
                json!(["zstd", "gzip", "identity"])
            );
            assert!(
                problem["detail"]
                    .as_str()
                    .unwrap()
                    .contains(accept_encoding)
            );
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cbor_batch_is_the_json_batch_item_for_item() {
    let app = spawn_app().await;
    let a = json!({ "target": covered_target(&app, 0), "rate_hz": 20.0 });
    let bad = json!({ "target": covered_target(&app, 1), "duration": 100.0 });
    let b = json!({ "target": covered_target(&app, 2), "duration": 0.8, "rate_hz": 25.0 });
    let batch = json!({ "requests": [a, bad, b] });
    let json_answer = post_raw(&app, "/generate/batch", &batch, &[]).await;
    assert_eq!(json_answer.status, 200);
    assert_eq!(json_answer.header(CONTENT_TYPE), "application/json");
    let cbor_answer = post_raw(
        &app,
        "/generate/batch",
        &batch,
        &[("accept", "application/cbor;q=1, application/json;q=0.1")],
    )
    .await;
    assert_eq!(cbor_answer.status, 200);
    assert_eq!(cbor_answer.header(CONTENT_TYPE), "application/cbor");
    let json_value: Value = serde_json::from_slice(&json_answer.bytes).unwrap();
    let (decoded, typed) = decode_cbor(&cbor_answer.bytes);
    assert_eq!(decoded, json_value);
    let results = json_value["results"].as_array().unwrap();
    assert_eq!(results.len(), 3);
    assert!(
        results[1]["error"]["detail"].is_string(),
        "the refusal is an item"
    );
    let points: usize = [0, 2]
        .iter()
        .map(|&i| results[i]["ok"]["points"].as_array().unwrap().len())
        .sum();
    assert_eq!(typed, 4 * points);
    // a batch refused as a whole stays a problem in JSON
    let refused = post_raw(
        &app,
        "/generate/batch",
        &json!({ "requests": [] }),
        &[("accept", "application/cbor")],
    )
    .await;
    assert_eq!(refused.status, 422);
    assert_eq!(refused.header(CONTENT_TYPE), "application/problem+json");
}

/// Python's `cbor2` (from PyPI, in a venv under target/ made by scripts/cbor2_venv.sh) decodes
/// the CBOR answers, and each number equals, bit for bit, the number of the JSON answer to the
/// same request (scripts/cbor_client_check.py).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cbor_answers_decode_with_python_cbor2_to_the_json_numbers() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let venv = tokio::process::Command::new(root.join("scripts/cbor2_venv.sh"))
        .current_dir(root)
        .output()
        .await
        .expect("run scripts/cbor2_venv.sh");
    let stderr = String::from_utf8_lossy(&venv.stderr);
    if venv.status.code() == Some(3) {
        println!("skipped: Python's cbor2 cannot be had here: {stderr}");
        return;
    }
    assert!(
        venv.status.success(),
        "scripts/cbor2_venv.sh failed: {stderr}"
    );
    let python = String::from_utf8_lossy(&venv.stdout)
        .lines()
        .last()
        .expect("the venv's python")
        .to_owned();

    let app = spawn_app().await;
    let dir = tempfile::tempdir().unwrap();
    let mut requests = vec![
        ("one_second_100hz", "/generate", one_second_at_100_hz(&app)),
        (
            "rate_250hz",
            "/generate",
            json!({ "target": covered_target(&app, 3), "duration": 0.7, "rate_hz": 250.0 }),
        ),
        (
            "eq5",
            "/generate",
            json!({ "target": covered_target(&app, 5), "synthesis": "eq5", "rate_hz": 40.0 }),
        ),
    ];
    requests.push((
        "batch",
        "/generate/batch",
        json!({ "requests": [
            { "target": covered_target(&app, 1), "rate_hz": 30.0 },
            { "target": [9.0, 9.0, 9.0] },
            { "target": covered_target(&app, 2), "duration": 1.3 },
        ] }),
    ));
    for (name, path, body) in &requests {
        let json_answer = post_raw(&app, path, body, &[]).await;
        let cbor_answer = post_raw(&app, path, body, &[("accept", "application/cbor")]).await;
        assert_eq!(json_answer.status, 200, "{name}");
        assert_eq!(cbor_answer.status, 200, "{name}");
        std::fs::write(dir.path().join(format!("{name}.json")), &json_answer.bytes).unwrap();
        std::fs::write(dir.path().join(format!("{name}.cbor")), &cbor_answer.bytes).unwrap();
    }
    let check = tokio::process::Command::new(&python)
        .arg(root.join("scripts/cbor_client_check.py"))
        .arg(dir.path())
        .output()
        .await
        .expect("run the cbor2 check");
    let stdout = String::from_utf8_lossy(&check.stdout);
    assert!(
        check.status.success(),
        "cbor2 disagrees with the JSON: {stdout}{}",
        String::from_utf8_lossy(&check.stderr)
    );
    println!("{stdout}");
    assert!(
        stdout.contains("answers=4 "),
        "every pair was compared: {stdout}"
    );
    let typed: usize = stdout
        .split("typed_arrays=")
        .nth(1)
        .and_then(|s| s.trim().parse().ok())
        .expect("the count of typed arrays");
    // four a point: at least those of the first two answers (101 and 176 points)
    assert!(typed >= 4 * (101 + 176), "{stdout}");
}
