//! JSON Schemas (draft 2020-12) of the MCAP channels, generated from the contract's
//! field tables, so that Foxglove and the official `mcap` readers decode every
//! message without project code. Each message is the payload's JSON object
//! ([`maglev_types::Described::write_json`]): the fields of the table, in order;
//! non-finite floats are written as `null`.

use maglev_types::{PayloadDesc, Scalar};
use serde_json::{Map, json};

/// The JSON Schema of `p`: every field required, described with its meaning and
/// unit.
pub fn of(p: &PayloadDesc) -> String {
    let mut props = Map::new();
    for f in p.fields {
        let item = match f.kind {
            // null: a non-finite value (JSON has no NaN or infinity).
            Scalar::F64 => json!({"type": ["number", "null"]}),
            Scalar::U8 | Scalar::U32 | Scalar::U64 => json!({"type": "integer", "minimum": 0}),
        };
        let mut v = if f.array {
            json!({"type": "array", "items": item, "minItems": f.len, "maxItems": f.len})
        } else {
            item
        };
        v["description"] = json!(format!("{} [{}]", f.doc_line(), f.unit));
        props.insert(f.name.to_string(), v);
    }
    let required: Vec<&str> = p.fields.iter().map(|f| f.name).collect();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": p.type_name,
        "description": p.doc_line(),
        "type": "object",
        "properties": props,
        "required": required,
        "additionalProperties": false,
    })
    .to_string()
}
