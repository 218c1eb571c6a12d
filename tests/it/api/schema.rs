//! A small JSON-schema check over the OpenAPI 3.0 document: enough of the vocabulary that the
//! document uses (`$ref`, `allOf`, `oneOf`, `type`, `nullable`, `enum`, `required`, `properties`,
//! `additionalProperties: false`, `items`, `minItems`, `maxItems`, `minimum`, `maximum`).

use serde_json::Value;

/// The OpenAPI document as JSON.
pub fn document() -> Value {
    serde_yaml::from_str(evomotion::http::state::OPENAPI_YAML).expect("openapi.yaml parses")
}

/// The schema named `name` under `components/schemas`.
pub fn named<'a>(doc: &'a Value, name: &str) -> &'a Value {
    doc.pointer(&format!("/components/schemas/{name}"))
        .unwrap_or_else(|| panic!("no schema {name}"))
}

fn resolve<'a>(doc: &'a Value, schema: &'a Value) -> &'a Value {
    match schema.get("$ref").and_then(Value::as_str) {
        Some(r) => {
            let pointer = r.strip_prefix('#').expect("local $ref");
            resolve(
                doc,
                doc.pointer(pointer)
                    .unwrap_or_else(|| panic!("dangling {r}")),
            )
        }
        None => schema,
    }
}

/// Every violation of `schema` by `value`, as `path: problem`.
pub fn violations(doc: &Value, schema: &Value, value: &Value) -> Vec<String> {
    let mut out = Vec::new();
    check(doc, schema, value, "$", &mut out);
    out
}

/// Panics with every violation unless `value` fits `schema`.
pub fn assert_fits(doc: &Value, schema: &Value, value: &Value) {
    let v = violations(doc, schema, value);
    assert!(v.is_empty(), "schema violations: {v:#?}\nvalue: {value:#}");
}

fn check(doc: &Value, schema: &Value, value: &Value, path: &str, out: &mut Vec<String>) {
    let schema = resolve(doc, schema);
    if value.is_null() && schema.get("nullable").and_then(Value::as_bool) == Some(true) {
        return;
    }
    if let Some(all) = schema.get("allOf").and_then(Value::as_array) {
        for s in all {
            check(doc, s, value, path, out);
        }
    }
    if let Some(one) = schema.get("oneOf").and_then(Value::as_array) {
        let fitting = one
            .iter()
            .filter(|s| violations(doc, s, value).is_empty())
            .count();
        if fitting != 1 {
            out.push(format!(
                "{path}: fits {fitting} of the oneOf alternatives, not exactly 1"
            ));
        }
    }
    if let Some(ty) = schema.get("type").and_then(Value::as_str) {
        let ok = match ty {
            "object" => value.is_object(),
            "array" => value.is_array(),
            "string" => value.is_string(),
            "number" => value.is_number(),
            "integer" => value.is_i64() || value.is_u64(),
            "boolean" => value.is_boolean(),
            other => panic!("schema type {other} not handled"),
        };
        if !ok {
            out.push(format!("{path}: expected {ty}, got {value}"));
            return;
        }
    }
    if let Some(options) = schema.get("enum").and_then(Value::as_array)
        && !options.contains(value)
    {
        out.push(format!("{path}: {value} is not one of {options:?}"));
    }
    if let Some(n) = value.as_f64() {
        if let Some(min) = schema.get("minimum").and_then(Value::as_f64)
            && n < min
        {
            out.push(format!("{path}: {n} < minimum {min}"));
        }
        if let Some(max) = schema.get("maximum").and_then(Value::as_f64)
            && n > max
        {
            out.push(format!("{path}: {n} > maximum {max}"));
        }
    }
    if let Some(items) = value.as_array() {
        if let Some(min) = schema.get("minItems").and_then(Value::as_u64)
            && (items.len() as u64) < min
        {
            out.push(format!("{path}: {} items < minItems {min}", items.len()));
        }
        if let Some(max) = schema.get("maxItems").and_then(Value::as_u64)
            && (items.len() as u64) > max
        {
            out.push(format!("{path}: {} items > maxItems {max}", items.len()));
        }
        if let Some(item_schema) = schema.get("items") {
            for (i, item) in items.iter().enumerate() {
                check(doc, item_schema, item, &format!("{path}[{i}]"), out);
            }
        }
    }
    if let Some(object) = value.as_object() {
        if let Some(required) = schema.get("required").and_then(Value::as_array) {
            for key in required.iter().filter_map(Value::as_str) {
                if !object.contains_key(key) {
                    out.push(format!("{path}: missing required `{key}`"));
                }
            }
        }
        let properties = schema.get("properties").and_then(Value::as_object);
        if let Some(properties) = properties {
            for (key, sub) in properties {
                if let Some(v) = object.get(key) {
                    check(doc, sub, v, &format!("{path}.{key}"), out);
                }
            }
        }
        if schema.get("additionalProperties") == Some(&Value::Bool(false)) {
            for key in object.keys() {
                if !properties.is_some_and(|p| p.contains_key(key)) {
                    out.push(format!("{path}: unexpected member `{key}`"));
                }
            }
        }
    }
}

/// The schema the document gives for `method path` answering `status` with `content_type`.
pub fn response_schema<'a>(
    doc: &'a Value,
    path: &str,
    method: &str,
    status: u16,
    content_type: &str,
) -> Result<&'a Value, String> {
    let operation = doc
        .pointer(&format!(
            "/paths/{}/{}",
            path.replace('~', "~0").replace('/', "~1"),
            method.to_ascii_lowercase()
        ))
        .ok_or_else(|| format!("{method} {path} is not documented"))?;
    let response = operation
        .pointer(&format!("/responses/{status}"))
        .or_else(|| operation.pointer("/responses/default"))
        .ok_or_else(|| format!("{method} {path} does not document status {status}"))?;
    let response = resolve(doc, response);
    let media = content_type.split(';').next().unwrap_or("").trim();
    response
        .pointer(&format!("/content/{}", media.replace('/', "~1")))
        .and_then(|c| c.get("schema"))
        .ok_or_else(|| format!("{method} {path} {status} does not document content type {media}"))
}

#[test]
fn the_checker_catches_what_it_claims_to() {
    let doc = document();
    let problem = named(&doc, "Problem");
    let good = serde_json::json!({"type": "urn:evomotion:problem:not-found", "title": "t", "status": 404, "detail": "d"});
    assert!(violations(&doc, problem, &good).is_empty());
    let bad = serde_json::json!({"type": "nope", "title": 1, "status": 200});
    let v = violations(&doc, problem, &bad);
    assert_eq!(v.len(), 4, "{v:?}");
    let request = named(&doc, "GenerateRequest");
    let extra = serde_json::json!({"target": [0.1, 0.2], "colour": "red", "duration": null});
    let v = violations(&doc, request, &extra);
    assert_eq!(v.len(), 2, "{v:?}");
}
