//! The JSON parse of a snapshot file: its memory estimated before it starts, and duplicate keys
//! refused naming the key and where.

use serde::Deserialize;
use serde_json::Value;

use super::{SnapshotError, path_text};

/// Bytes a parsed JSON value takes per value it holds, about: serde_json's `Value` is 32 bytes,
/// arrays grow by doubling, and an object's key is a `String` in a map node.
pub const PARSE_BYTES_PER_VALUE: u64 = 48;

/// The memory parsing a JSON text takes, estimated from its bytes as they stream past (fed a
/// chunk at a time, in order) without parsing it: the parse holds a tree whose size depends on
/// how many values the text has more than on its length (`[0,0,0,…]` takes 16 times its size,
/// a snapshot file about 3), so a service can admit the parse by memory before it starts it.
#[derive(Debug, Default, Clone)]
pub struct ParseMemory {
    bytes: u64,
    pub(super) values: u64,
    in_string: bool,
    escaped: bool,
}

impl ParseMemory {
    /// Counts `chunk`, the next bytes of the text.
    pub fn feed(&mut self, chunk: &[u8]) {
        self.bytes += chunk.len() as u64;
        for &b in chunk {
            if self.in_string {
                if self.escaped {
                    self.escaped = false;
                } else if b == b'\\' {
                    self.escaped = true;
                } else if b == b'"' {
                    self.in_string = false;
                }
            } else {
                match b {
                    b'"' => self.in_string = true,
                    // every value but the first of a container follows a comma, every container
                    // opens with a bracket, every key is followed by a colon
                    b',' | b'[' | b'{' | b':' => self.values += 1,
                    _ => {}
                }
            }
        }
    }

    /// The estimate, bytes: the text's own length (strings are copied) plus
    /// [`PARSE_BYTES_PER_VALUE`] per value.
    pub fn estimate(&self) -> u64 {
        self.bytes + PARSE_BYTES_PER_VALUE * (self.values + 1)
    }
}

/// JSON syntax pass, tracking the path so that a syntax error names where it happened. An object
/// that repeats a key is refused naming the key ([`SnapshotError::Field`]), as `POST /generate`
/// refuses one: which of the two was meant is not known, and serde_json's `Value` would keep the
/// last without a word.
pub(super) fn parse_value(bytes: &[u8]) -> Result<Value, SnapshotError> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let parse_error = |path: String, e: serde_json::Error| SnapshotError::Parse {
        line: e.line(),
        column: e.column(),
        field: path,
        message: e.to_string(),
    };
    let value: Value = serde_path_to_error::deserialize::<_, UniqueKeys>(&mut de)
        .map_err(|e| {
            let path = path_text(e.path());
            let inner = e.into_inner();
            if inner.is_data() {
                SnapshotError::Field {
                    field: path,
                    problem: inner.to_string(),
                }
            } else {
                parse_error(path, inner)
            }
        })?
        .0;
    de.end()
        .map_err(|e| parse_error("(after the top-level value)".into(), e))?;
    Ok(value)
}

/// A JSON value whose objects name each key once (see [`parse_value`]).
struct UniqueKeys(Value);

impl<'de> Deserialize<'de> for UniqueKeys {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_any(UniqueKeysVisitor)
    }
}

struct UniqueKeysVisitor;

impl<'de> serde::de::Visitor<'de> for UniqueKeysVisitor {
    type Value = UniqueKeys;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a JSON value")
    }

    fn visit_bool<E>(self, v: bool) -> Result<UniqueKeys, E> {
        Ok(UniqueKeys(Value::Bool(v)))
    }

    fn visit_i64<E>(self, v: i64) -> Result<UniqueKeys, E> {
        Ok(UniqueKeys(Value::from(v)))
    }

    fn visit_u64<E>(self, v: u64) -> Result<UniqueKeys, E> {
        Ok(UniqueKeys(Value::from(v)))
    }

    fn visit_f64<E>(self, v: f64) -> Result<UniqueKeys, E> {
        // serde_json parses no infinite or NaN number; were there one, it would be null, as
        // serde_json's own Value makes it
        Ok(UniqueKeys(Value::from(v)))
    }

    fn visit_str<E>(self, v: &str) -> Result<UniqueKeys, E> {
        Ok(UniqueKeys(Value::String(v.to_owned())))
    }

    fn visit_string<E>(self, v: String) -> Result<UniqueKeys, E> {
        Ok(UniqueKeys(Value::String(v)))
    }

    fn visit_unit<E>(self) -> Result<UniqueKeys, E> {
        Ok(UniqueKeys(Value::Null))
    }

    fn visit_none<E>(self) -> Result<UniqueKeys, E> {
        Ok(UniqueKeys(Value::Null))
    }

    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<UniqueKeys, A::Error> {
        let mut items = Vec::with_capacity(seq.size_hint().unwrap_or(0));
        while let Some(UniqueKeys(item)) = seq.next_element()? {
            items.push(item);
        }
        Ok(UniqueKeys(Value::Array(items)))
    }

    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<UniqueKeys, A::Error> {
        use serde::de::Error as _;
        let mut object = serde_json::Map::new();
        while let Some(key) = map.next_key::<String>()? {
            if object.contains_key(&key) {
                return Err(A::Error::custom(format!(
                    "the key `{key}` appears twice in one object; give each key once"
                )));
            }
            let UniqueKeys(value) = map.next_value()?;
            object.insert(key, value);
        }
        Ok(UniqueKeys(Value::Object(object)))
    }
}
