//! The snapshot file format, version 1: serde layout, canonical bytes, checksum, timestamps, ids.
//!
//! A snapshot is one JSON object:
//!
//! ```text
//! { "format": "evomotion-snapshot", "format_version": 1,
//!   "id": "...", "created_at": "2026-12-13T04:12:25Z", "parent_id": null | "...", "description": "...",
//!   "robot": { "name", "urdf" (full URDF text), "base_link", "tip_link", "joint_names": [...],
//!              "lower": [...], "upper": [...], "velocity": [...], "effort": [...] },   // null = unbounded
//!   "structure": { "spec": "general:6" }
//!              | { "spec": "clustered:3x2x1:3", "box_min": [x,y,z], "box_max": [x,y,z],
//!                  "cells": [[primitive indices, spread order] × nx·ny·nz] },            // linear cell order
//!   "rest_posture": [q × nv], "grid_samples": 101,
//!   "primitives": [ { "id", "condition": [x,y,z], "duration": T, "origin": {"kind":"human","source":..}
//!                     | {"kind":"evolved","generation":g, "hand_from_ancestor"?: true}, "cost": J,
//!                     "samples": [[q × nv] × 101], "human"?: [[q × nv] × 101],
//!                     "hand"?: [[q × nv] × 101] } ],
//!   "evolution": null | { "params": {...}, "history": [ {generation, total_cost, mean_cost, survivors,
//!                                                       human_drift} ] },
//!   "checksum": "sha256:<64 lowercase hex>" }
//! ```
//!
//! Units are SI (m, s, rad, N·m; costs N²·m²·s). Unknown fields are refused.
//!
//! The **canonical bytes** are the JSON value with the top-level `"checksum"` set to `""`, written
//! compactly (no whitespace) with every object's keys in byte order, numbers and strings as
//! `serde_json` prints them; the checksum is the SHA-256 of those bytes ([`checksum_of`]).
//! `serde_json` (with `float_roundtrip`) prints the shortest text that parses back to the same `f64`,
//! so parse → serialise is the identity and a loaded file re-hashes to its stored checksum. The file
//! on disk is the same value laid out for reading (keys in byte order, one line per sample row, see
//! `write_readable`);
//! whitespace and key order do not enter the checksum.

use std::fmt::Write as _;

use jiff::Timestamp;
use nalgebra::DMatrix;
use serde::ser::SerializeSeq;
use serde::{Deserialize, Serialize, Serializer};
use serde_json::Value;
use sha2::{Digest, Sha256};

use super::{EvolutionRecord, RobotSpec};
use crate::database::Origin;

/// The value of the `format` field.
pub const FORMAT: &str = "evomotion-snapshot";
/// The newest format version this build reads and writes. Version 2 adds the optional
/// `mean_path_deviation_mm` to the evolution history rows; a snapshot without it is written as
/// version 1, byte for byte as before (so the checksums of version-1 files do not change).
pub const FORMAT_VERSION: u32 = 2;
/// The oldest format version this build reads.
pub const OLDEST_FORMAT_VERSION: u32 = 1;
/// Longest accepted snapshot id.
pub const MAX_ID_LEN: usize = 100;

/// The file object as written (borrows the snapshot; fields in canonical order).
#[derive(Serialize)]
pub(crate) struct FileView<'a> {
    pub format: &'static str,
    pub format_version: u32,
    pub id: &'a str,
    pub created_at: &'a str,
    pub parent_id: Option<&'a str>,
    pub description: &'a str,
    pub robot: &'a RobotSpec,
    pub structure: StructureView<'a>,
    pub rest_posture: &'a [f64],
    pub grid_samples: usize,
    pub primitives: Vec<PrimitiveView<'a>>,
    pub evolution: Option<&'a EvolutionRecord>,
    pub checksum: &'a str,
}

/// `structure` as written.
#[derive(Serialize)]
pub(crate) struct StructureView<'a> {
    pub spec: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub box_min: Option<[f64; 3]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub box_max: Option<[f64; 3]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cells: Option<&'a [Vec<usize>]>,
}

/// One primitive as written.
#[derive(Serialize)]
pub(crate) struct PrimitiveView<'a> {
    pub id: &'a str,
    pub condition: [f64; 3],
    pub duration: f64,
    pub origin: &'a Origin,
    pub cost: f64,
    pub samples: Rows<'a>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub human: Option<Rows<'a>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hand: Option<Rows<'a>>,
}

/// A matrix written as an array of rows.
pub(crate) struct Rows<'a>(pub &'a DMatrix<f64>);

impl Serialize for Rows<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let m = self.0;
        let mut rows = serializer.serialize_seq(Some(m.nrows()))?;
        for k in 0..m.nrows() {
            let row: Vec<f64> = m.row(k).iter().copied().collect();
            rows.serialize_element(&row)?;
        }
        rows.end()
    }
}

/// The file object as read (owned; unknown fields refused).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct FileData {
    #[expect(dead_code, reason = "checked on the raw JSON before typed parsing")]
    pub format: String,
    #[expect(dead_code, reason = "checked on the raw JSON before typed parsing")]
    pub format_version: u32,
    pub id: String,
    pub created_at: String,
    #[serde(default)]
    pub parent_id: Option<String>,
    pub description: String,
    pub robot: RobotSpec,
    pub structure: StructureData,
    pub rest_posture: Vec<f64>,
    pub grid_samples: usize,
    pub primitives: Vec<PrimitiveData>,
    #[serde(default)]
    pub evolution: Option<EvolutionRecord>,
    pub checksum: String,
}

/// `structure` as read.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct StructureData {
    pub spec: String,
    #[serde(default)]
    pub box_min: Option<[f64; 3]>,
    #[serde(default)]
    pub box_max: Option<[f64; 3]>,
    #[serde(default)]
    pub cells: Option<Vec<Vec<usize>>>,
}

/// One primitive as read.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct PrimitiveData {
    pub id: String,
    pub condition: [f64; 3],
    pub duration: f64,
    pub origin: Origin,
    pub cost: f64,
    pub samples: Vec<Vec<f64>>,
    #[serde(default)]
    pub human: Option<Vec<Vec<f64>>>,
    #[serde(default)]
    pub hand: Option<Vec<Vec<f64>>>,
}

/// `"sha256:<hex>"` of `bytes`.
pub fn sha256_tag(bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    let mut out = String::with_capacity(7 + 64);
    out.push_str("sha256:");
    for b in digest.iter() {
        // writing to a String cannot fail
        let _ = write!(out, "{b:02x}");
    }
    out
}

/// The snapshot checksum of a parsed file: `"sha256:<hex>"` of its canonical bytes (the value with
/// the top-level `"checksum"` blanked, compact, keys sorted).
pub fn checksum_of(value: &Value) -> String {
    // the canonical bytes go straight into the hash, a buffer at a time: a copy of them as large
    // as the file was a share of a load's peak memory
    let mut hasher = HashWriter(Sha256::new());
    {
        let mut out = std::io::BufWriter::with_capacity(1 << 16, &mut hasher);
        write_canonical(&mut out, value, true);
        // hashing cannot fail, so neither can this flush
        let _ = std::io::Write::flush(&mut out);
    }
    let digest = hasher.0.finalize();
    let mut tag = String::with_capacity(7 + 64);
    tag.push_str("sha256:");
    for b in digest.iter() {
        // writing to a String cannot fail
        let _ = write!(tag, "{b:02x}");
    }
    tag
}

/// An `io::Write` that hashes what is written to it.
struct HashWriter(Sha256);

impl std::io::Write for HashWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.update(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Compact JSON with object keys in byte order; `blank_checksum` replaces a `"checksum"` member of
/// this (top-level) object by `""`. The writer is a hash, which never fails: the results of the
/// writes are not looked at.
fn write_canonical(out: &mut impl std::io::Write, value: &Value, blank_checksum: bool) {
    match value {
        Value::Array(items) => {
            let _ = out.write_all(b"[");
            for (i, item) in items.iter().enumerate() {
                if i > 0 {
                    let _ = out.write_all(b",");
                }
                write_canonical(out, item, false);
            }
            let _ = out.write_all(b"]");
        }
        Value::Object(map) => {
            let mut keys: Vec<&String> = map.keys().collect();
            keys.sort_unstable();
            let _ = out.write_all(b"{");
            for (i, key) in keys.into_iter().enumerate() {
                if i > 0 {
                    let _ = out.write_all(b",");
                }
                let _ = serde_json::to_writer(&mut *out, key);
                let _ = out.write_all(b":");
                if blank_checksum && key == "checksum" {
                    let _ = out.write_all(b"\"\"");
                } else {
                    write_canonical(out, &map[key.as_str()], false);
                }
            }
            let _ = out.write_all(b"}");
        }
        scalar => {
            let _ = serde_json::to_writer(&mut *out, scalar);
        }
    }
}

/// Whether `tag` is `"sha256:"` followed by 64 lowercase hex digits.
pub fn is_sha256_tag(tag: &str) -> bool {
    tag.strip_prefix("sha256:").is_some_and(|hex| {
        hex.len() == 64
            && hex
                .bytes()
                .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
    })
}

/// Checks a snapshot id: 1–100 characters of `A–Z a–z 0–9 . _ -`, not starting with `.`, so that
/// an id is always a safe file name.
///
/// # Errors
/// The problem, in words.
pub fn check_id(id: &str) -> Result<(), String> {
    if id.is_empty() {
        return Err("must not be empty".into());
    }
    if id.len() > MAX_ID_LEN {
        return Err(format!("longer than {MAX_ID_LEN} characters"));
    }
    if id.starts_with('.') {
        return Err("must not start with '.'".into());
    }
    if let Some(c) = id
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-')))
    {
        return Err(format!(
            "character {c:?} not allowed (letters, digits, '.', '_', '-')"
        ));
    }
    Ok(())
}

/// The current time as RFC 3339 UTC with whole seconds, e.g. `2026-12-13T04:12:25Z`.
pub fn now_rfc3339() -> String {
    Timestamp::from_second(Timestamp::now().as_second())
        .unwrap_or(Timestamp::UNIX_EPOCH)
        .to_string()
}

/// The current time as RFC 3339 UTC with milliseconds, e.g. `2026-12-13T04:12:25.120Z`.
pub fn now_rfc3339_millis() -> String {
    let now = Timestamp::now();
    let millis = now.as_millisecond();
    Timestamp::from_millisecond(millis)
        .map(|t| format!("{t:.3}"))
        .unwrap_or_else(|_| now.to_string())
}

/// RFC 3339 UTC text of a Unix time in whole seconds (times beyond year 9999 are written as the
/// last second jiff represents).
pub fn rfc3339_from_unix(secs: u64) -> String {
    i64::try_from(secs)
        .ok()
        .and_then(|secs| Timestamp::from_second(secs).ok())
        .unwrap_or(Timestamp::MAX)
        .to_string()
}

/// Checks RFC 3339 UTC: `YYYY-MM-DDTHH:MM:SS[.fraction]Z` with valid ranges (parsed by jiff's
/// `strtime`, so a date that does not exist, such as February 30, is refused).
///
/// # Errors
/// The problem, in words (jiff's reason included).
pub fn check_rfc3339_utc(text: &str) -> Result<(), String> {
    jiff::fmt::strtime::parse("%Y-%m-%dT%H:%M:%S%.fZ", text)
        .and_then(|time| time.to_datetime())
        .map(|_| ())
        .map_err(|e| {
            format!("{text:?} is not an RFC 3339 UTC time like 2026-12-13T04:12:25Z ({e})")
        })
}

/// Lays out a JSON value for reading: objects and arrays of containers one item per line (two-space
/// indent), arrays of scalars (a sample row, a condition, a cell) on one line. Numbers and strings
/// are printed by `serde_json`, so the text parses back to the same value.
pub(crate) fn write_readable(out: &mut Vec<u8>, value: &Value, indent: usize) {
    let pad = |out: &mut Vec<u8>, n: usize| out.extend(std::iter::repeat_n(b' ', 2 * n));
    match value {
        Value::Array(items)
            if !items.is_empty() && items.iter().any(|v| v.is_array() || v.is_object()) =>
        {
            out.extend_from_slice(b"[\n");
            for (i, item) in items.iter().enumerate() {
                pad(out, indent + 1);
                write_readable(out, item, indent + 1);
                out.extend_from_slice(if i + 1 < items.len() { b",\n" } else { b"\n" });
            }
            pad(out, indent);
            out.push(b']');
        }
        Value::Object(map) if !map.is_empty() => {
            out.extend_from_slice(b"{\n");
            for (i, (key, item)) in map.iter().enumerate() {
                pad(out, indent + 1);
                // serialising a string or a Value into a Vec cannot fail
                let _ = serde_json::to_writer(&mut *out, key);
                out.extend_from_slice(b": ");
                write_readable(out, item, indent + 1);
                out.extend_from_slice(if i + 1 < map.len() { b",\n" } else { b"\n" });
            }
            pad(out, indent);
            out.push(b'}');
        }
        scalar_or_flat => {
            let _ = serde_json::to_writer(&mut *out, scalar_or_flat);
        }
    }
}

/// serde helpers for limit vectors: a non-finite bound is written as `null` ("unbounded") and
/// `null` is read back as −∞ (lower) or +∞ (upper, velocity, effort).
pub(crate) mod bounds {
    use serde::{Deserialize, Deserializer, Serializer};

    /// Writes finite values as numbers and the rest as `null`.
    pub fn serialize<S: Serializer>(values: &[f64], serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_seq(values.iter().map(|v| v.is_finite().then_some(*v)))
    }

    /// Reads a lower bound vector: `null` → −∞.
    pub fn lower<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Vec<f64>, D::Error> {
        let raw = Vec::<Option<f64>>::deserialize(deserializer)?;
        Ok(raw
            .into_iter()
            .map(|v| v.unwrap_or(f64::NEG_INFINITY))
            .collect())
    }

    /// Reads an upper bound vector: `null` → +∞.
    pub fn upper<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Vec<f64>, D::Error> {
        let raw = Vec::<Option<f64>>::deserialize(deserializer)?;
        Ok(raw
            .into_iter()
            .map(|v| v.unwrap_or(f64::INFINITY))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sha256_tag_matches_the_known_digest_of_abc() {
        assert_eq!(
            sha256_tag(b"abc"),
            "sha256:ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert!(is_sha256_tag(&sha256_tag(b"")));
        assert!(!is_sha256_tag("sha256:BA7816"));
        assert!(!is_sha256_tag(&sha256_tag(b"x").to_uppercase()));
    }

    #[test]
    fn checksum_ignores_key_order_whitespace_and_the_stored_checksum_only() {
        let a: Value =
            serde_json::from_str(r#"{"b":[1.5,{"y":1,"x":2}],"checksum":"sha256:00","a":"s"}"#)
                .unwrap();
        let b: Value = serde_json::from_str(
            "{ \"a\": \"s\", \"checksum\": \"other\",\n \"b\": [1.5, {\"x\": 2, \"y\": 1}] }",
        )
        .unwrap();
        assert_eq!(checksum_of(&a), checksum_of(&b));
        assert_eq!(
            checksum_of(&a),
            sha256_tag(br#"{"a":"s","b":[1.5,{"x":2,"y":1}],"checksum":""}"#)
        );
        let c: Value =
            serde_json::from_str(r#"{"a":"s","b":[1.5,{"x":2,"y":1.0}],"checksum":""}"#).unwrap();
        assert_ne!(checksum_of(&a), checksum_of(&c));
    }

    #[test]
    fn unix_times_format_as_rfc3339_utc() {
        assert_eq!(rfc3339_from_unix(0), "1970-01-01T00:00:00Z");
        // 2000-02-29 (a leap day) 12:34:56
        assert_eq!(rfc3339_from_unix(951_827_696), "2000-02-29T12:34:56Z");
        assert_eq!(rfc3339_from_unix(1_796_443_945), "2026-12-05T04:12:25Z");
        check_rfc3339_utc(&now_rfc3339()).unwrap();
    }

    #[test]
    fn rfc3339_check_refuses_malformed_times() {
        check_rfc3339_utc("2026-12-13T04:12:25.123Z").unwrap();
        check_rfc3339_utc("2024-02-29T23:59:59.000000001Z").unwrap();
        // the refusal says what a good time looks like and why this one is not
        let err = check_rfc3339_utc("2026-02-30T00:00:00Z").unwrap_err();
        assert!(
            err.contains("2026-12-13T04:12:25Z") && err.contains("2026-02-30"),
            "{err}"
        );
        for bad in [
            "2026-12-13 04:12:25Z",
            "2026-12-13T04:12:25+01:00",
            "2026-02-30T00:00:00Z",
            "2025-02-29T00:00:00Z",
            "2026-13-01T00:00:00Z",
            "2026-12-13T24:00:00Z",
            "2026-12-13T04:12:25.Z",
            "2026-12-13T04:12:25",
            "2026-12-13T04:12:25Zjunk",
            "yesterday",
            "",
        ] {
            assert!(check_rfc3339_utc(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn ids_are_safe_file_names() {
        check_id("snap-2026_12.a").unwrap();
        for bad in ["", ".hidden", "a/b", "a b", "é", &"x".repeat(101)] {
            assert!(check_id(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn readable_layout_parses_back_to_the_same_value() {
        let value: Value = serde_json::json!({
            "a": [[1.0, 2.5e-300], [3.0, -0.0]], "b": [], "c": {}, "d": "x\ny", "e": [1, 2], "f": [{"g": null}]
        });
        let mut out = Vec::new();
        write_readable(&mut out, &value, 0);
        let text = String::from_utf8(out).unwrap();
        assert!(text.contains("\n    [1.0,2.5e-300],\n"), "{text}");
        let back: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(back, value);
    }
}
