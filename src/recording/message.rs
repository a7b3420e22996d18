//! Typed decoding of one JSON message into a row of its channel's fields.
//!
//! The decoder walks the JSON once, straight into `f64`s, with no generic
//! JSON value in between, and is stricter than the schema's JSON parser
//! needs to be:
//!
//! - a key that appears twice is refused (a generic map keeps the last one
//!   silently);
//! - a key the schema does not list, or a missing field, is refused;
//! - a number must be finite; an integer field (a count) must be written as
//!   an integer within its range — no fraction, no exponent form, nothing
//!   beyond 64 bits;
//! - a boolean field must be `true` or `false`.

use std::fmt;

use serde::de::{self, DeserializeSeed, MapAccess, Visitor};

use super::{Field, FieldKind};

/// Decodes `data` (one JSON object) into `row`, one value per field, in
/// field order. The error says which field and why.
pub fn decode_row(fields: &[Field], data: &[u8], row: &mut Vec<f64>) -> Result<(), String> {
    row.clear();
    row.resize(fields.len(), 0.0);
    let mut de = serde_json::Deserializer::from_slice(data);
    RowSeed { fields, row }
        .deserialize(&mut de)
        .and_then(|()| de.end())
        .map_err(|e| {
            if e.is_data() {
                format!("message is invalid: {e}")
            } else {
                format!("message is not valid JSON: {e}")
            }
        })
}

struct RowSeed<'a> {
    fields: &'a [Field],
    row: &'a mut [f64],
}

impl<'de> DeserializeSeed<'de> for RowSeed<'_> {
    type Value = ();
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de> Visitor<'de> for RowSeed<'_> {
    type Value = ();

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a JSON object")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        let mut seen = vec![false; self.fields.len()];
        while let Some(k) = map.next_key_seed(KeySeed {
            fields: self.fields,
        })? {
            let field = &self.fields[k];
            if seen[k] {
                return Err(de::Error::custom(format_args!(
                    "duplicate key `{}`",
                    field.name
                )));
            }
            seen[k] = true;
            self.row[k] = map.next_value_seed(ValueSeed { field })?;
        }
        if let Some(k) = seen.iter().position(|s| !s) {
            return Err(de::Error::custom(format_args!(
                "field {} missing",
                self.fields[k].name
            )));
        }
        Ok(())
    }
}

/// A key, resolved to its field's index.
struct KeySeed<'a> {
    fields: &'a [Field],
}

impl<'de> DeserializeSeed<'de> for KeySeed<'_> {
    type Value = usize;
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<usize, D::Error> {
        d.deserialize_str(self)
    }
}

impl<'de> Visitor<'de> for KeySeed<'_> {
    type Value = usize;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a field name")
    }
    fn visit_str<E: de::Error>(self, key: &str) -> Result<usize, E> {
        self.fields
            .iter()
            .position(|f| f.name == key)
            .ok_or_else(|| {
                E::custom(format_args!(
                    "message has a field `{key}` the schema does not list"
                ))
            })
    }
}

/// One field's value.
struct ValueSeed<'a> {
    field: &'a Field,
}

impl<'de> DeserializeSeed<'de> for ValueSeed<'_> {
    type Value = f64;
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<f64, D::Error> {
        match self.field.kind {
            FieldKind::Bool => d.deserialize_bool(self),
            _ => d.deserialize_any(self),
        }
    }
}

impl ValueSeed<'_> {
    /// An integer value checked against an integer field's range.
    fn integer<E: de::Error>(&self, v: i128) -> Result<f64, E> {
        match self.field.kind {
            FieldKind::Integer { min, max } => {
                if v < i128::from(min) || v > i128::from(max) {
                    Err(E::custom(format_args!(
                        "field {} is {v}, outside {min}..={max}",
                        self.field.name
                    )))
                } else {
                    Ok(v as f64)
                }
            }
            _ => Ok(v as f64),
        }
    }
}

impl<'de> Visitor<'de> for ValueSeed<'_> {
    type Value = f64;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match self.field.kind {
            FieldKind::Number { .. } => {
                write!(f, "field {} to be a finite number", self.field.name)
            }
            FieldKind::Integer { .. } => write!(f, "field {} to be an integer", self.field.name),
            FieldKind::Bool => write!(f, "field {} to be a boolean", self.field.name),
        }
    }

    fn visit_bool<E: de::Error>(self, v: bool) -> Result<f64, E> {
        match self.field.kind {
            FieldKind::Bool => Ok(f64::from(u8::from(v))),
            _ => Err(E::invalid_type(de::Unexpected::Bool(v), &self)),
        }
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<f64, E> {
        self.integer(i128::from(v))
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<f64, E> {
        self.integer(i128::from(v))
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<f64, E> {
        match self.field.kind {
            FieldKind::Number { .. } if v.is_finite() => Ok(v),
            FieldKind::Number { .. } => Err(E::custom(format_args!(
                "field {} is {v}, not a finite number",
                self.field.name
            ))),
            _ => Err(E::invalid_type(de::Unexpected::Float(v), &self)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fields() -> Vec<Field> {
        vec![
            Field {
                name: "speed_rpm".into(),
                unit: "rpm".into(),
                kind: FieldKind::Number { decimals: 3 },
            },
            Field {
                name: "edges".into(),
                unit: "edges".into(),
                kind: FieldKind::Integer {
                    min: 0,
                    max: 1 << 31,
                },
            },
            Field {
                name: "brakes".into(),
                unit: "".into(),
                kind: FieldKind::Bool,
            },
        ]
    }

    fn decode(s: &str) -> Result<Vec<f64>, String> {
        let mut row = Vec::new();
        decode_row(&fields(), s.as_bytes(), &mut row).map(|()| row)
    }

    #[test]
    fn decodes_in_field_order_whatever_the_key_order() {
        assert_eq!(
            decode(r#"{"edges":3,"brakes":true,"speed_rpm":-12.5}"#).unwrap(),
            vec![-12.5, 3.0, 1.0]
        );
        assert_eq!(
            decode(r#"{"speed_rpm":7,"edges":0,"brakes":false}"#).unwrap(),
            vec![7.0, 0.0, 0.0]
        );
    }

    #[test]
    fn refuses_what_a_generic_map_would_let_through() {
        for (msg, what) in [
            (
                r#"{"speed_rpm":1,"speed_rpm":2,"edges":1,"brakes":true}"#,
                "duplicate key `speed_rpm`",
            ),
            (
                r#"{"speed_rpm":1,"edges":-1,"brakes":true}"#,
                "outside 0..=",
            ),
            (r#"{"speed_rpm":1,"edges":1.5,"brakes":true}"#, "integer"),
            (r#"{"speed_rpm":1,"edges":1e3,"brakes":true}"#, "integer"),
            (
                r#"{"speed_rpm":1,"edges":99999999999999999999999,"brakes":true}"#,
                "integer",
            ),
            (r#"{"speed_rpm":1,"edges":1,"brakes":1}"#, "boolean"),
            (
                r#"{"speed_rpm":"1","edges":1,"brakes":true}"#,
                "finite number",
            ),
            (
                r#"{"speed_rpm":null,"edges":1,"brakes":true}"#,
                "finite number",
            ),
            (r#"{"speed_rpm":1e999,"edges":1,"brakes":true}"#, "JSON"),
            (r#"{"speed_rpm":1,"edges":1}"#, "field brakes missing"),
            (
                r#"{"speed_rpm":1,"edges":1,"brakes":true,"x":0}"#,
                "field `x` the schema does not list",
            ),
            (
                r#"{"speed_rpm":1,"edges":1,"brakes":true} x"#,
                "not valid JSON",
            ),
            (r#"[1,2,3]"#, "a JSON object"),
        ] {
            let e = decode(msg).expect_err(msg);
            assert!(e.contains(what), "{msg}: {e}");
        }
    }
}
