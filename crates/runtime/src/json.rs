//! A payload as JSON, from its field table: the values of a CDR message by field
//! name, and a JSON Schema of the type (each field's unit and meaning as its
//! description). Used by the report (recorded messages) and the live view.

use maglev_types::desc::{FieldDesc, PayloadDesc, Scalar};
use serde_json::{Map, Value, json};

/// The fields of the CDR message `data` of the type `desc` by name (non-finite
/// floats become null); `None` if the message is too short or not CDR.
pub fn cdr_json(desc: &PayloadDesc, data: &[u8]) -> Option<Value> {
    let mut obj = Map::new();
    for f in desc.fields {
        let bits = maglev_types::cdr::field_bits(f, data)?;
        let vals: Vec<Value> = bits
            .iter()
            .map(|b| match f.kind {
                Scalar::F64 => json!(f64::from_bits(*b)),
                _ => json!(b),
            })
            .collect();
        let v = if f.array {
            Value::Array(vals)
        } else {
            vals.into_iter().next().unwrap_or(Value::Null)
        };
        obj.insert(f.name.to_string(), v);
    }
    Some(Value::Object(obj))
}

fn field_schema(f: &FieldDesc) -> Value {
    let scalar = match f.kind {
        Scalar::F64 => "number",
        _ => "integer",
    };
    let description = format!("{} [{}]", f.doc_line(), f.unit);
    if f.array {
        json!({"type": "array", "items": {"type": scalar}, "minItems": f.len, "maxItems": f.len, "description": description})
    } else {
        json!({"type": scalar, "description": description})
    }
}

/// A JSON Schema (draft 2020-12) of the type `desc`: an object with one property
/// per field.
pub fn json_schema(desc: &PayloadDesc) -> Value {
    let props: Map<String, Value> = desc
        .fields
        .iter()
        .map(|f| (f.name.to_string(), field_schema(f)))
        .collect();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": desc.type_name,
        "type": "object",
        "properties": props,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
    use super::*;
    use maglev_types::Described;

    #[test]
    fn a_message_reads_back_by_field_name_and_the_schema_names_every_field() {
        let e = maglev_types::Event {
            kind: 7,
            tick: 42,
            value: 1.5,
            a: [1, 2, 3, 4],
            ..maglev_types::Event::default()
        };
        let mut buf = Vec::new();
        e.write_cdr(&mut buf);
        let v = cdr_json(&maglev_types::Event::DESC, &buf).unwrap();
        assert_eq!(v["tick"], 42);
        assert_eq!(v["value"], 1.5);
        assert_eq!(v["a"], json!([1, 2, 3, 4]));
        let s = json_schema(&maglev_types::Event::DESC);
        for f in maglev_types::Event::DESC.fields {
            assert!(s["properties"][f.name].is_object(), "{}", f.name);
        }
        assert_eq!(s["properties"]["a"]["type"], "array");
        assert!(cdr_json(&maglev_types::Event::DESC, &buf[..8]).is_none());
    }
}
