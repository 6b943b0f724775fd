//! Checked access to the JSON files of a BOP dataset: every failure becomes a
//! [`DataError`] that names the file and the place in it (`image 3, instance
//! 0, key "cam_t_m2c"`).

use std::path::Path;

use serde_json::{Map, Value};

use crate::{DataError, Result};

/// Reads and parses a JSON file. A missing file is [`DataError::Io`]; bad
/// JSON (including `NaN`, which JSON does not allow) is
/// [`DataError::Format`] with serde's line and column.
pub(crate) fn read(path: &Path) -> Result<Value> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| DataError::format(path, format!("invalid JSON: {e}")))
}

/// The location of a value inside a file, for error messages.
#[derive(Clone, Copy)]
pub(crate) struct At<'a> {
    pub(crate) path: &'a Path,
    pub(crate) what: &'a str,
}

impl<'a> At<'a> {
    pub(crate) fn new(path: &'a Path, what: &'a str) -> Self {
        Self { path, what }
    }

    /// A [`DataError::Format`] about this location.
    pub(crate) fn err(&self, msg: impl std::fmt::Display) -> DataError {
        if self.what.is_empty() {
            DataError::format(self.path, msg.to_string())
        } else {
            DataError::format(self.path, format!("{}: {msg}", self.what))
        }
    }

    /// A [`DataError::Geom`] about this location.
    pub(crate) fn geom(&self, context: &str, source: bb8_core::GeomError) -> DataError {
        let ctx = if self.what.is_empty() {
            context.to_string()
        } else {
            format!("{}: {context}", self.what)
        };
        DataError::geom(self.path, ctx, source)
    }
}

/// `v` as an object.
pub(crate) fn object<'v>(at: At<'_>, v: &'v Value) -> Result<&'v Map<String, Value>> {
    v.as_object()
        .ok_or_else(|| at.err(format!("expected an object, found {}", kind(v))))
}

/// `v` as an array.
pub(crate) fn array<'v>(at: At<'_>, v: &'v Value) -> Result<&'v Vec<Value>> {
    v.as_array()
        .ok_or_else(|| at.err(format!("expected an array, found {}", kind(v))))
}

/// The value of a required key.
pub(crate) fn field<'v>(at: At<'_>, obj: &'v Map<String, Value>, key: &str) -> Result<&'v Value> {
    obj.get(key)
        .ok_or_else(|| at.err(format!("missing key \"{key}\"")))
}

/// A finite number under `key`.
pub(crate) fn f64_field(at: At<'_>, obj: &Map<String, Value>, key: &str) -> Result<f64> {
    number(at, key, field(at, obj, key)?)
}

/// A finite number under an optional `key`.
pub(crate) fn opt_f64_field(
    at: At<'_>,
    obj: &Map<String, Value>,
    key: &str,
) -> Result<Option<f64>> {
    obj.get(key).map(|v| number(at, key, v)).transpose()
}

/// An unsigned 32-bit integer under `key`.
pub(crate) fn u32_field(at: At<'_>, obj: &Map<String, Value>, key: &str) -> Result<u32> {
    let v = field(at, obj, key)?;
    v.as_u64()
        .and_then(|n| u32::try_from(n).ok())
        .ok_or_else(|| {
            at.err(format!(
                "key \"{key}\": expected an unsigned integer, found {v}"
            ))
        })
}

/// A signed integer under `key` (BOP writes −1 for an empty box).
pub(crate) fn i64_field(at: At<'_>, obj: &Map<String, Value>, key: &str) -> Result<i64> {
    let v = field(at, obj, key)?;
    v.as_i64()
        .ok_or_else(|| at.err(format!("key \"{key}\": expected an integer, found {v}")))
}

/// Exactly `N` finite numbers under `key`.
pub(crate) fn f64_array_field<const N: usize>(
    at: At<'_>,
    obj: &Map<String, Value>,
    key: &str,
) -> Result<[f64; N]> {
    f64_array(at, key, field(at, obj, key)?)
}

/// Exactly `N` finite numbers in `v`; `key` names it in messages.
pub(crate) fn f64_array<const N: usize>(at: At<'_>, key: &str, v: &Value) -> Result<[f64; N]> {
    let items = v.as_array().ok_or_else(|| {
        at.err(format!(
            "key \"{key}\": expected an array of {N} numbers, found {}",
            kind(v)
        ))
    })?;
    if items.len() != N {
        return Err(at.err(format!(
            "key \"{key}\": expected {N} numbers, found {}",
            items.len()
        )));
    }
    let mut out = [0.0; N];
    for (o, item) in out.iter_mut().zip(items) {
        *o = number(at, key, item)?;
    }
    Ok(out)
}

/// Exactly `N` integers under `key`.
pub(crate) fn i64_array_field<const N: usize>(
    at: At<'_>,
    obj: &Map<String, Value>,
    key: &str,
) -> Result<[i64; N]> {
    let v = field(at, obj, key)?;
    let items = v
        .as_array()
        .filter(|a| a.len() == N)
        .ok_or_else(|| at.err(format!("key \"{key}\": expected {N} integers, found {v}")))?;
    let mut out = [0; N];
    for (o, item) in out.iter_mut().zip(items) {
        *o = item
            .as_i64()
            .ok_or_else(|| at.err(format!("key \"{key}\": expected {N} integers, found {v}")))?;
    }
    Ok(out)
}

/// A finite number.
fn number(at: At<'_>, key: &str, v: &Value) -> Result<f64> {
    let x = v
        .as_f64()
        .ok_or_else(|| at.err(format!("key \"{key}\": expected a number, found {v}")))?;
    if x.is_finite() {
        Ok(x)
    } else {
        Err(at.err(format!("key \"{key}\": non-finite number {x}")))
    }
}

/// A BOP id written as an object key (`"3"`, `"000003"`).
pub(crate) fn id_key(at: At<'_>, key: &str) -> Result<u32> {
    key.parse::<u32>()
        .map_err(|_| at.err(format!("key \"{key}\" is not an unsigned integer id")))
}

/// The JSON type of `v`, for messages.
fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}
