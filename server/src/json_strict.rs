//! Duplicate keys in JSON documents, refused. JSON parsers disagree about `{"seed": 1, "seed":
//! 2}` (serde_json's `Value` keeps the last, a derived struct refuses it), so a spec could mean
//! one thing to `wiprig run` and another to the server, or to whatever tool wrote it. Both read
//! a spec through [`check_unique_keys`] first, over the whole document, the parts kept as raw
//! JSON (plant parameters, disturbance scripts) included.

use serde::de::{self, DeserializeSeed, Deserializer, MapAccess, SeqAccess, Visitor};
use std::cell::RefCell;
use std::collections::HashSet;
use std::fmt;

/// A key named twice in one object, and where.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{path}: `{key}` is given twice in the same object (a key may appear once)")]
pub struct DuplicateKey {
    /// Where the second one is, as spec errors name fields: `scenarios[0].duration_s`.
    pub path: String,
    pub key: String,
}

/// Refuses a document that names a key twice in one object. Text that is not JSON passes: the
/// parser that reads it next says what is wrong with it, and where.
pub fn check_unique_keys(text: impl AsRef<[u8]>) -> Result<(), DuplicateKey> {
    let found = RefCell::new(None);
    let mut de = serde_json::Deserializer::from_slice(text.as_ref());
    let _ = Node {
        at: &Path::Root,
        found: &found,
    }
    .deserialize(&mut de);
    match found.into_inner() {
        Some(dup) => Err(dup),
        None => Ok(()),
    }
}

/// Where a value sits, as a list linked through the stack (nothing allocated per value).
enum Path<'a> {
    Root,
    Key(&'a Path<'a>, &'a str),
    Index(&'a Path<'a>, usize),
}

impl fmt::Display for Path<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Path::Root => Ok(()),
            Path::Key(Path::Root, k) => f.write_str(k),
            Path::Key(up, k) => write!(f, "{up}.{k}"),
            Path::Index(up, i) => write!(f, "{up}[{i}]"),
        }
    }
}

/// Walks one value, recording the first duplicate it meets (then stops the parse).
#[derive(Clone, Copy)]
struct Node<'a> {
    at: &'a Path<'a>,
    found: &'a RefCell<Option<DuplicateKey>>,
}

impl<'de> DeserializeSeed<'de> for Node<'_> {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Node<'_> {
    type Value = ();

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("any JSON value")
    }

    fn visit_bool<E>(self, _: bool) -> Result<(), E> {
        Ok(())
    }
    fn visit_i64<E>(self, _: i64) -> Result<(), E> {
        Ok(())
    }
    fn visit_u64<E>(self, _: u64) -> Result<(), E> {
        Ok(())
    }
    fn visit_f64<E>(self, _: f64) -> Result<(), E> {
        Ok(())
    }
    fn visit_str<E>(self, _: &str) -> Result<(), E> {
        Ok(())
    }
    fn visit_unit<E>(self) -> Result<(), E> {
        Ok(())
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        let mut i = 0;
        loop {
            let at = Path::Index(self.at, i);
            let node = Node {
                at: &at,
                found: self.found,
            };
            if seq.next_element_seed(node)?.is_none() {
                return Ok(());
            }
            i += 1;
        }
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        let mut seen = HashSet::new();
        // Keys come unescaped: `"a"` and `"\u0061"` are the same key, as any parser sees it.
        while let Some(key) = map.next_key::<String>()? {
            if seen.contains(&key) {
                let at = Path::Key(self.at, &key);
                *self.found.borrow_mut() = Some(DuplicateKey {
                    path: at.to_string(),
                    key: key.clone(),
                });
                return Err(de::Error::custom("duplicate key"));
            }
            {
                let at = Path::Key(self.at, &key);
                map.next_value_seed(Node {
                    at: &at,
                    found: self.found,
                })?;
            }
            seen.insert(key);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dup(text: &str) -> Option<String> {
        check_unique_keys(text).err().map(|d| d.path)
    }

    #[test]
    fn finds_the_first_duplicate_with_its_path() {
        assert_eq!(dup(r#"{"seed": 1, "seed": 2}"#).as_deref(), Some("seed"));
        assert_eq!(
            dup(
                r#"{"scenarios": [{"name": "a"}, {"name": "b", "duration_s": 1, "duration_s": 2}]}"#
            )
            .as_deref(),
            Some("scenarios[1].duration_s")
        );
        assert_eq!(
            dup(r#"{"spec": {"plant": {"params": {"m": 1, "\u006d": 2}}}}"#).as_deref(),
            Some("spec.plant.params.m")
        );
    }

    #[test]
    fn unique_keys_and_non_json_pass() {
        assert_eq!(
            dup(r#"{"a": {"x": 1}, "b": {"x": 1}, "c": [{"x": 1}, {"x": 2}]}"#),
            None
        );
        assert_eq!(dup("[1, 2.5, null, true, \"s\"]"), None);
        // Not JSON: for the real parser to report.
        assert_eq!(dup(r#"{"a": 1, "b""#), None);
        // A duplicate before the syntax error is still one.
        assert_eq!(dup(r#"{"a": 1, "a": 2,"#).as_deref(), Some("a"));
    }
}
