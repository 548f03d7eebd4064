use super::*;
use crate::worst;

#[test]
fn a_nan_maximum_stays_nan() {
    assert!(worst(1.0, f64::NAN).is_nan());
    assert!(worst(worst(f64::NAN, 1.0), 2.0).is_nan());
    assert_eq!(worst(1.0, 2.0), 2.0);
    let mut t = maglev_types::PlantTruth::default();
    assert!(truth_is_finite(&t));
    t.velocity_m_s[1] = f64::INFINITY;
    assert!(!truth_is_finite(&t));
}

#[test]
fn non_finite_commands_are_rejected_and_large_ones_scaled_as_a_vector() {
    let ok = ActuatorCommand {
        control_currents_a: [1.0, -2.0, 3.0, 0.0, 0.5, -0.5],
        axial_imbalance_a: 10.0,
        ..ActuatorCommand::default()
    };
    assert_eq!(check_command(&ok, 131.0), CommandCheck::Valid);
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut c = ok;
        c.control_currents_a[4] = bad;
        assert_eq!(check_command(&c, 131.0), CommandCheck::NonFinite);
        let mut c = ok;
        c.axial_imbalance_a = bad;
        assert_eq!(check_command(&c, 131.0), CommandCheck::NonFinite);
    }
    let big = ActuatorCommand {
        control_currents_a: [1e6, -2e6, 0.0, 0.0, 5e5, 0.0],
        axial_imbalance_a: -1e6,
        ..ActuatorCommand::default()
    };
    let CommandCheck::Clamped(c, peak) = check_command(&big, 100.0) else {
        unreachable!("a 2e6 A command must be clamped")
    };
    assert_eq!(peak, 2e6);
    assert_eq!(c.control_currents_a, [50.0, -100.0, 0.0, 0.0, 25.0, 0.0]);
    assert_eq!(c.axial_imbalance_a, -100.0);
    // Exactly at the limit (as the PID scales it) passes.
    let at = ActuatorCommand {
        control_currents_a: [100.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ..ActuatorCommand::default()
    };
    assert_eq!(check_command(&at, 100.0), CommandCheck::Valid);
}
