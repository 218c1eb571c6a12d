//! The marker filter (`evomotion::demos::filter`) against scipy.signal: `butter`, `sosfilt_zi` and
//! `sosfiltfilt(padtype="even", padlen=n-1)` values in `tests/fixtures/filter/scipy_sosfiltfilt.json`
//! (made once by `scripts/oracle/scipy_filter.py`; this test needs no Python).

use std::path::Path;

use evomotion::demos::filter::ZeroPhaseLowpass;
use serde_json::Value;

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

#[test]
fn the_zero_phase_butterworth_matches_scipy_sosfiltfilt() {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/filter/scipy_sosfiltfilt.json");
    let fixture: Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("fixture")).expect("json");
    let cases = fixture["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 12);
    for case in cases {
        let name = case["name"].as_str().expect("name");
        let cutoff = case["cutoff_hz"].as_f64().expect("cutoff");
        let rate = case["rate_hz"].as_f64().expect("rate");
        let filter = ZeroPhaseLowpass::new(cutoff, rate).expect("valid filter");
        let s = filter.section();
        let sos = numbers(&case["sos"]);
        let ours = [s.b[0], s.b[1], s.b[2], 1.0, s.a[0], s.a[1]];
        for (a, b) in ours.iter().zip(&sos) {
            assert!(
                (a - b).abs() < 1e-13,
                "{name} {cutoff} Hz: sos {ours:?} vs {sos:?}"
            );
        }
        let zi = numbers(&case["zi"]);
        let our_zi = s.steady_state();
        for (a, b) in our_zi.iter().zip(&zi) {
            assert!((a - b).abs() < 1e-12, "{name}: zi {our_zi:?} vs {zi:?}");
        }
        let x = numbers(&case["x"]);
        let want = numbers(&case["y"]);
        let got = filter.apply(&x);
        assert_eq!(got.len(), want.len());
        let scale = want.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        for (k, (a, b)) in got.iter().zip(&want).enumerate() {
            assert!(
                (a - b).abs() <= 1e-10 * scale,
                "{name} {cutoff} Hz, sample {k}: {a} vs scipy {b}"
            );
        }
    }
}
