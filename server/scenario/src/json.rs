//! Strict JSON reading: every error names the file, the key path and the
//! problem (`file: key: problem`).
use crate::ScenarioError;
use serde_json::{Map, Value};

/// A checked JSON object. An optional key given as `null` reads as absent
/// ([`Obj::get`]); a required key given as `null` is refused by the reader of
/// its type ("expected …, got null").
pub(crate) struct Obj<'v>(&'v Map<String, Value>);

impl<'v> Obj<'v> {
    /// The value of `key`, `None` when it is absent or `null`.
    pub(crate) fn get(&self, key: &str) -> Option<&'v Value> {
        self.0.get(key).filter(|v| !v.is_null())
    }
    /// Every key of the object, `null` values included (a shape key given as
    /// `null` is a shape the reader refuses, not a missing shape).
    pub(crate) fn keys(&self) -> impl Iterator<Item = &'v String> {
        self.0.keys()
    }
    /// Whether `key` is given (not absent, not `null`).
    pub(crate) fn contains_key(&self, key: &str) -> bool {
        self.get(key).is_some()
    }
}

impl<'v> std::ops::Index<&str> for Obj<'v> {
    type Output = Value;
    /// The value of a required key (present, checked by [`P::obj`]).
    fn index(&self, key: &str) -> &Value {
        &self.0[key]
    }
}

/// Reader of one file's JSON values; errors carry its name.
pub(crate) struct P<'a> {
    /// File name as given.
    pub(crate) file: &'a str,
}

impl P<'_> {
    pub(crate) fn err(&self, key: &str, problem: impl Into<String>) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.file.to_string(),
            key: if key.is_empty() {
                "(root)".into()
            } else {
                key.to_string()
            },
            problem: problem.into(),
        }
    }
    pub(crate) fn obj<'v>(
        &self,
        key: &str,
        v: &'v Value,
        allowed: &[&str],
        required: &[&str],
    ) -> Result<Obj<'v>, ScenarioError> {
        let m = v
            .as_object()
            .ok_or_else(|| self.err(key, format!("expected an object, got {}", kind(v))))?;
        for k in m.keys() {
            if !allowed.contains(&k.as_str()) {
                return Err(self.err(
                    &join(key, k),
                    format!("unknown key (expected one of: {})", allowed.join(", ")),
                ));
            }
        }
        for r in required {
            if !m.contains_key(*r) {
                return Err(self.err(&join(key, r), "missing required key"));
            }
        }
        Ok(Obj(m))
    }
    pub(crate) fn num(&self, key: &str, v: &Value) -> Result<f64, ScenarioError> {
        let x = v
            .as_f64()
            .ok_or_else(|| self.err(key, format!("expected a number, got {}", kind(v))))?;
        if !x.is_finite() {
            return Err(self.err(key, "expected a finite number"));
        }
        Ok(x)
    }
    pub(crate) fn nonneg(&self, key: &str, v: &Value) -> Result<f64, ScenarioError> {
        let x = self.num(key, v)?;
        if x < 0.0 {
            return Err(self.err(key, format!("must be ≥ 0, got {x}")));
        }
        Ok(x)
    }
    pub(crate) fn positive(&self, key: &str, v: &Value) -> Result<f64, ScenarioError> {
        let x = self.num(key, v)?;
        if x <= 0.0 {
            return Err(self.err(key, format!("must be > 0, got {x}")));
        }
        Ok(x)
    }
    pub(crate) fn uint(&self, key: &str, v: &Value) -> Result<u64, ScenarioError> {
        v.as_u64().ok_or_else(|| {
            self.err(
                key,
                format!("expected a non-negative integer, got {}", short(v)),
            )
        })
    }
    pub(crate) fn vec(&self, key: &str, v: &Value, n: usize) -> Result<Vec<f64>, ScenarioError> {
        let a = v
            .as_array()
            .ok_or_else(|| self.err(key, format!("expected {n} numbers, got {}", kind(v))))?;
        if a.len() != n {
            return Err(self.err(key, format!("expected {n} numbers, got {}", a.len())));
        }
        a.iter()
            .enumerate()
            .map(|(i, x)| self.num(&format!("{key}[{i}]"), x))
            .collect()
    }
    pub(crate) fn arr<'v>(&self, key: &str, v: &'v Value) -> Result<&'v Vec<Value>, ScenarioError> {
        v.as_array()
            .ok_or_else(|| self.err(key, format!("expected an array, got {}", kind(v))))
    }
}

pub(crate) fn join(a: &str, b: &str) -> String {
    if a.is_empty() {
        b.to_string()
    } else {
        format!("{a}.{b}")
    }
}

pub(crate) fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

pub(crate) fn short(v: &Value) -> String {
    let s = v.to_string();
    if s.len() > 40 {
        format!("{}…", &s[..40])
    } else {
        s
    }
}
