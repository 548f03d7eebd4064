//! The binary recording format: every payload as a ROS 2 message definition
//! (`ros2msg` schema) and its CDR encoding (`cdr` message encoding), both derived
//! from the field tables. Foxglove and the Python `mcap-ros2-support` reader decode
//! them without project code, and every recorded value reads back bit for bit, NaN
//! included.
//!
//! The CDR body of a payload is its `#[repr(C)]` layout without the trailing
//! padding: every field is a scalar or a fixed array of scalars at its natural
//! alignment, which is CDR's rule too (checked for every payload by a test).

use crate::desc::{FieldDesc, PayloadDesc, Scalar};

pub use crate::desc::HEADER_LE;

/// ROS 2 spelling of a scalar kind.
pub const fn ros2_type(k: Scalar) -> &'static str {
    match k {
        Scalar::U8 => "uint8",
        Scalar::U32 => "uint32",
        Scalar::U64 => "uint64",
        Scalar::F64 => "float64",
    }
}

/// The MCAP schema name of a payload: `maglev::SensorFrameV1` → `maglev/msg/SensorFrameV1`.
pub fn schema_name(d: &PayloadDesc) -> String {
    let short = d.type_name.rsplit("::").next().unwrap_or(d.name);
    format!("maglev/msg/{short}")
}

/// The ROS 2 message definition of a payload: one line per field, its unit and
/// meaning as a comment.
pub fn ros2msg(d: &PayloadDesc) -> String {
    let mut out = String::new();
    for f in d.fields {
        let ty = ros2_type(f.kind);
        let decl = if f.array {
            format!("{ty}[{}] {}", f.len, f.name)
        } else {
            format!("{ty} {}", f.name)
        };
        out.push_str(&format!("{decl} # [{}] {}\n", f.unit, f.doc_line()));
    }
    out
}

/// Length of the CDR body: the end of the last field.
pub fn body_len(d: &PayloadDesc) -> usize {
    d.fields.last().map_or(0, |f| f.offset + f.size())
}

/// Whether every field sits where CDR puts it (natural alignment, in order, no gap
/// beyond alignment padding).
pub fn layout_matches(d: &PayloadDesc) -> bool {
    let mut pos = 0usize;
    for f in d.fields {
        let a = f.kind.size();
        pos = pos.div_ceil(a) * a;
        if pos != f.offset {
            return false;
        }
        pos += f.size();
    }
    true
}

/// A decoded field: its scalars' raw bits as `u64` (floats by `to_bits`), so that
/// nothing is lost.
pub fn field_bits(f: &FieldDesc, message: &[u8]) -> Option<Vec<u64>> {
    let body = message.get(HEADER_LE.len()..)?;
    if message.get(..2) != Some(&HEADER_LE[..2]) {
        return None;
    }
    let size = f.kind.size();
    (0..f.len)
        .map(|i| {
            let at = f.offset + i * size;
            let b = body.get(at..at + size)?;
            Some(match f.kind {
                Scalar::U8 => u64::from(b[0]),
                Scalar::U32 => u64::from(u32::from_le_bytes(b.try_into().ok()?)),
                Scalar::U64 | Scalar::F64 => u64::from_le_bytes(b.try_into().ok()?),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

    use super::*;
    use crate::desc::Described;
    use crate::{ActuatorCommand, LoopStats, PAYLOADS, PlantTruth};

    #[test]
    fn every_payload_has_the_cdr_layout() {
        for d in PAYLOADS {
            assert!(layout_matches(d), "{}", d.name);
            assert!(body_len(d) <= d.size, "{}", d.name);
        }
    }

    #[test]
    fn cdr_keeps_every_bit_nan_included() {
        let cmd = ActuatorCommand {
            tick: u64::MAX,
            control_currents_a: [0.1, -0.0, f64::NAN, f64::INFINITY, 5e-324, -1e300],
            status: 7,
            ..ActuatorCommand::default()
        };
        let mut out = Vec::new();
        cmd.write_cdr(&mut out);
        assert_eq!(
            out.len(),
            HEADER_LE.len() + body_len(&ActuatorCommand::DESC)
        );
        let d = ActuatorCommand::DESC;
        let cur = d.field("control_currents_a").unwrap();
        let bits = field_bits(cur, &out).unwrap();
        let want: Vec<u64> = cmd.control_currents_a.iter().map(|v| v.to_bits()).collect();
        assert_eq!(bits, want);
        assert_eq!(
            field_bits(d.field("tick").unwrap(), &out).unwrap(),
            [u64::MAX]
        );
        assert_eq!(field_bits(d.field("status").unwrap(), &out).unwrap(), [7]);
        // Read back as the struct: every bit.
        let back = ActuatorCommand::read_cdr(&out).unwrap();
        assert_eq!(back.tick, cmd.tick);
        let bits = |c: &ActuatorCommand| c.control_currents_a.map(f64::to_bits);
        assert_eq!(bits(&back), bits(&cmd));
        assert!(ActuatorCommand::read_cdr(&out[..out.len() - 1]).is_none());
        // A payload with u32 and u8 fields too.
        let s = LoopStats {
            service: 3,
            digest: [0xAB; 32],
            max_excursion: [0.0, f64::NAN, -0.0, 1e-300],
            ..LoopStats::default()
        };
        let mut out = Vec::new();
        s.write_cdr(&mut out);
        let d = LoopStats::DESC;
        assert_eq!(field_bits(d.field("service").unwrap(), &out).unwrap(), [3]);
        assert_eq!(
            field_bits(d.field("digest").unwrap(), &out).unwrap(),
            vec![0xAB; 32]
        );
        assert_eq!(
            field_bits(d.field("max_excursion").unwrap(), &out).unwrap(),
            [0.0, f64::NAN, -0.0, 1e-300].map(f64::to_bits)
        );
    }

    #[test]
    fn the_message_definition_names_every_field() {
        let text = ros2msg(&PlantTruth::DESC);
        assert!(text.contains("float64[3] position_m # [m]"), "{text}");
        assert!(text.contains("uint64 tick # [1]"), "{text}");
        assert_eq!(text.lines().count(), PlantTruth::DESC.fields.len());
        assert_eq!(schema_name(&PlantTruth::DESC), "maglev/msg/PlantTruthV1");
    }
}
