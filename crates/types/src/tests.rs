//! The payloads' layouts and field tables, the handshake check, the code tables.

use super::*;

#[cfg(feature = "iceoryx2")]
#[test]
fn type_names_are_versioned() {
    use iceoryx2::prelude::ZeroCopySend;
    // SAFETY: `type_name` is unsafe only because a wrong manual impl could lie; the
    // derive generates it from the attribute.
    #[allow(unsafe_code)]
    let names = unsafe {
        [
            SensorFrame::type_name(),
            ActuatorCommand::type_name(),
            PlantTruth::type_name(),
            LoopStats::type_name(),
            Handshake::type_name(),
        ]
    };
    assert_eq!(
        names,
        [
            "maglev::SensorFrameV1",
            "maglev::ActuatorCommandV1",
            "maglev::PlantTruthV1",
            "maglev::LoopStatsV4",
            "maglev::Handshake",
        ]
    );
}

#[test]
fn canonical_bytes_cover_everything_but_the_host_stamp() {
    let a = PlantTruth {
        tick: 3,
        flags: 1,
        position_m: [1.0, 2.0, 3.0],
        motoring_current_a: 5.0,
        ..PlantTruth::default()
    };
    let b = PlantTruth {
        publish_time_ns: 99,
        ..a
    };
    let bytes = |t: &PlantTruth| CanonicalBuf::default().of(t).to_vec();
    assert_eq!(bytes(&a).len(), TRUTH_CANONICAL_LEN);
    assert_eq!(TRUTH_CANONICAL_LEN, core::mem::size_of::<PlantTruth>() - 8);
    assert_eq!(bytes(&a), bytes(&b));
    let c = PlantTruth {
        stale_ticks: 1,
        ..a
    };
    assert_ne!(bytes(&a), bytes(&c));
    let d = PlantTruth {
        motoring_current_a: 5.5,
        ..a
    };
    assert_ne!(bytes(&a), bytes(&d));
    // Every float field is checked.
    assert!(a.all_finite());
    let mut e = a;
    e.disturbance_torque_nm[2] = f64::NAN;
    assert!(!e.all_finite());
    // Field order, little-endian, the stamp left out.
    assert_eq!(bytes(&a)[..8], 3u64.to_le_bytes());
    assert_eq!(bytes(&a)[24..32], 1.0f64.to_le_bytes());
}

#[test]
fn field_tables_match_the_structs() {
    for p in PAYLOADS {
        // Fields are contiguous apart from explicit padding: each starts where the
        // previous ended (rounded up to its alignment), the last ends at the size.
        let mut end = 0;
        for f in p.fields {
            assert_eq!(f.offset, end, "{}.{}: implicit padding", p.name, f.name);
            end = f.offset + f.size();
            assert!(!f.unit.is_empty(), "{}.{} has no unit", p.name, f.name);
            assert!(!f.doc_line().is_empty(), "{}.{} has no doc", p.name, f.name);
        }
        assert_eq!(end, p.size, "{}: fields do not fill the struct", p.name);
        assert!(!p.doc_line().is_empty());
    }
    assert_eq!(SensorFrame::DESC.type_name, "maglev::SensorFrameV1");
    let f = ActuatorCommand::DESC.field("control_currents_a");
    assert_eq!(
        f.map(|f| (f.kind, f.len, f.unit)),
        Some((Scalar::F64, 6, "A"))
    );
}

#[test]
fn handshake_round_trips_the_publisher_id_and_names() {
    let id = 0x0123_4567_89ab_cdef_fedc_ba98_7654_3210_u128;
    let h = Handshake::new(runner::RUST_SDK, "rust test", 42, id);
    assert_eq!(h.publisher_id(), id);
    assert_eq!(
        fixed_to_string(&h.command_type_name),
        "maglev::ActuatorCommandV1"
    );
    assert_eq!(h.command_type_size, 104);
    assert_eq!(h.magic.to_le_bytes(), *b"MAGLEVHS");
    let cut: [u8; 4] = fixed_str("aé€b");
    assert_eq!(fixed_to_string(&cut), "aé");
}

#[test]
fn every_event_kind_has_a_name() {
    for &k in event_kind::ALL {
        assert_ne!(event_kind::name(k), "unknown", "{k}");
    }
}

#[test]
fn a_handshake_is_refused_for_the_first_rule_it_breaks() {
    let cone = &<Cone as Machine>::DESC;
    let mb = &<MbMotorMachine as Machine>::DESC;
    let h = Handshake::for_machine(cone, runner::BUILTIN, "t", 7, 1);
    assert_eq!(h.validate(cone, Some(7)), Ok(()));
    assert_eq!(h.validate(cone, None), Ok(()));
    let reason = |h: &Handshake, m, n| h.validate(m, n).map_err(|r| r.reason);
    assert_eq!(reason(&h, cone, Some(8)), Err(refusal::WRONG_NONCE));
    assert_eq!(reason(&h, mb, Some(7)), Err(refusal::CONTRACT_MISMATCH));
    let mut old = h;
    old.contract_version = CONTRACT_VERSION - 1;
    let r = old.validate(cone, Some(7)).unwrap_err();
    assert_eq!(r.reason, refusal::CONTRACT_MISMATCH);
    assert!(
        r.detail.contains(&format!(
            "contract version: controller {}, plant {}",
            CONTRACT_VERSION - 1,
            CONTRACT_VERSION
        )),
        "{r}"
    );
    let mut junk = old;
    junk.magic = 0;
    assert_eq!(reason(&junk, cone, Some(8)), Err(refusal::NOT_MAGLEV));
    // The allocation-free verdict is the same rule.
    for (m, n) in [(cone, Some(7)), (cone, Some(8)), (mb, None)] {
        assert_eq!(h.refusal(m, n), reason(&h, m, n).err());
    }
    assert_eq!(junk.refusal(cone, None), Some(refusal::NOT_MAGLEV));
    let r = h.validate(mb, None).unwrap_err();
    assert!(
        r.to_string().starts_with(
            "contract_mismatch (sensor type: controller expects `maglev::SensorFrameV1`"
        ),
        "{r}"
    );
}

#[test]
fn service_names_are_namespaced() {
    assert_eq!(service_name("t1", Stream::Sensor), "maglev/t1/sensor");
    assert_eq!(service_name("t1", Stream::Command), "maglev/t1/command");
    assert_ne!(
        service_name("a", Stream::Truth),
        service_name("b", Stream::Truth)
    );
}
