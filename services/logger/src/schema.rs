//! JSON Schemas (draft 2020-12) of the MCAP channels, so that Foxglove and the
//! official `mcap` readers decode every message without project code.

use serde_json::{Map, Value, json};

/// A field type.
#[derive(Debug, Clone, Copy)]
enum Ty {
    Int,
    Num,
    Str,
    Bool,
    Nums(usize),
    Ints(usize),
}

fn prop(ty: Ty, desc: &str) -> Value {
    let mut v = match ty {
        Ty::Int => json!({"type": "integer"}),
        Ty::Num => json!({"type": "number"}),
        Ty::Str => json!({"type": "string"}),
        Ty::Bool => json!({"type": "boolean"}),
        Ty::Nums(n) => {
            json!({"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n})
        }
        Ty::Ints(n) => {
            json!({"type": "array", "items": {"type": "integer"}, "minItems": n, "maxItems": n})
        }
    };
    v["description"] = json!(desc);
    v
}

fn object(title: &str, desc: &str, fields: &[(&str, Ty, &str)]) -> String {
    let mut props = Map::new();
    for (name, ty, d) in fields {
        props.insert((*name).to_string(), prop(*ty, d));
    }
    let required: Vec<&str> = fields.iter().map(|f| f.0).collect();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": desc,
        "type": "object",
        "properties": props,
        "required": required,
    })
    .to_string()
}

/// `maglev::SensorFrameV1`.
pub fn sensor() -> String {
    use Ty::*;
    object(
        "maglev::SensorFrameV1",
        "Position and speed sensor sample published by the plant every control period.",
        &[
            ("tick", Int, "control tick k"),
            ("sim_time_ns", Int, "simulated time of the sample, ns"),
            (
                "publish_time_ns",
                Int,
                "host CLOCK_MONOTONIC at publish, ns",
            ),
            ("upper_x_m", Num, "upper radial sensor x, m"),
            ("upper_y_m", Num, "upper radial sensor y, m"),
            ("lower_x_m", Num, "lower radial sensor x, m"),
            ("lower_y_m", Num, "lower radial sensor y, m"),
            ("axial_z_m", Num, "axial sensor z (CM height minus hz), m"),
            ("rotor_speed_rad_s", Num, "rotor speed, rad/s"),
        ],
    )
}

/// `maglev::ActuatorCommandV1`.
pub fn command() -> String {
    use Ty::*;
    object(
        "maglev::ActuatorCommandV1",
        "Control currents answering one sensor frame.",
        &[
            ("tick", Int, "tick of the answered sensor frame"),
            (
                "frame_publish_time_ns",
                Int,
                "publish stamp of the answered frame, ns",
            ),
            (
                "receive_time_ns",
                Int,
                "when the controller received the frame, ns",
            ),
            (
                "publish_time_ns",
                Int,
                "when the controller published this command, ns",
            ),
            (
                "control_currents_a",
                Nums(6),
                "lateral control currents A_U, B_U, C_U, A_L, B_L, C_L, A",
            ),
            ("axial_imbalance_a", Num, "axial imbalance current dI_P, A"),
            ("controller_id", Int, "controller instance id"),
            (
                "status",
                Int,
                "status bits: 1 saturated, 2 current limited, 4 safe state, 8 bad input",
            ),
            ("reserved", Int, "padding, 0"),
        ],
    )
}

/// `maglev::PlantTruthV1`.
pub fn truth() -> String {
    use Ty::*;
    object(
        "maglev::PlantTruthV1",
        "Ground truth of the plant after a control tick (world frame, z up).",
        &[
            ("tick", Int, "control tick k (state at k*T)"),
            ("sim_time_ns", Int, "simulated time, ns"),
            (
                "publish_time_ns",
                Int,
                "host CLOCK_MONOTONIC at publish, ns",
            ),
            (
                "command_tick",
                Int,
                "tick of the command applied next (2^64-1: none)",
            ),
            ("position_m", Nums(3), "CM position, m"),
            ("velocity_m_s", Nums(3), "CM velocity, m/s"),
            (
                "orientation_wxyz",
                Nums(4),
                "orientation quaternion body to world, w x y z",
            ),
            ("angular_velocity_rad_s", Nums(3), "angular velocity, rad/s"),
            ("linear_momentum", Nums(3), "linear momentum, kg m/s"),
            (
                "angular_momentum",
                Nums(3),
                "angular momentum about the CM, kg m^2/s",
            ),
            ("tilt_rad", Nums(2), "tilt angles theta_x, theta_y, rad"),
            ("rotor_angle_rad", Num, "rotor angle about its axis, rad"),
            ("rotor_speed_rad_s", Num, "rotor speed, rad/s"),
            ("stator_force_n", Nums(3), "stator force on the rotor, N"),
            (
                "stator_torque_nm",
                Nums(3),
                "stator torque about the CM, N m",
            ),
            (
                "disturbance_force_n",
                Nums(3),
                "external disturbance force, N",
            ),
            (
                "disturbance_torque_nm",
                Nums(3),
                "external disturbance torque, N m",
            ),
            (
                "applied_currents_a",
                Nums(6),
                "lateral control currents flowing (with noise), A",
            ),
            ("axial_imbalance_a", Num, "axial imbalance flowing, A"),
            ("motoring_current_a", Num, "motoring current amplitude, A"),
            ("stale_ticks", Int, "ticks so far without a fresh command"),
            (
                "flags",
                Int,
                "bit 0 safe state applied, bit 1 out of limits",
            ),
            ("reserved", Int, "padding, 0"),
        ],
    )
}

/// Loop statistics (`maglev::LoopStatsV1`, with the service named and the digest in
/// hex).
pub fn stats() -> String {
    use Ty::*;
    object(
        "maglev::LoopStatsV1",
        "Loop statistics of one service, about once a second and once at the end (is_final).",
        &[
            ("service", Str, "plant, controller or logger"),
            ("is_final", Bool, "last sample of this service"),
            ("tick", Int, "current control tick"),
            ("sim_time_ns", Int, "simulated time of that tick, ns"),
            (
                "publish_time_ns",
                Int,
                "host CLOCK_MONOTONIC at publish, ns",
            ),
            ("iterations", Int, "loop iterations so far"),
            ("deadline_misses", Int, "deadline misses so far"),
            (
                "overruns",
                Int,
                "periods skipped (controller: frames skipped) so far",
            ),
            (
                "stale_ticks",
                Int,
                "plant: ticks without a fresh command so far",
            ),
            (
                "safe_state_ticks",
                Int,
                "plant: ticks in the safe state so far",
            ),
            (
                "published",
                Int,
                "plant: sensor frames, controller: commands, logger: messages written",
            ),
            ("published_aux", Int, "plant: truth samples published"),
            (
                "interval_max_jitter_ns",
                Int,
                "largest period jitter since the previous sample, ns",
            ),
            (
                "interval_max_exec_ns",
                Int,
                "largest execution time since the previous sample, ns",
            ),
            (
                "max_radial_m",
                Num,
                "plant: largest radial CM displacement so far, m",
            ),
            ("max_tilt_rad", Num, "plant: largest tilt so far, rad"),
            ("max_axial_m", Num, "plant: largest |z| so far, m"),
            (
                "cpu_user_ns",
                Int,
                "user CPU time of the process so far, ns",
            ),
            (
                "cpu_sys_ns",
                Int,
                "system CPU time of the process so far, ns",
            ),
            (
                "max_rss_kib",
                Int,
                "peak resident set size of the process so far, KiB",
            ),
            (
                "digest",
                Str,
                "plant, final sample: SHA-256 of the truth trajectory, hex",
            ),
        ],
    )
}

/// Events (`maglev::EventV1` with service and kind named).
pub fn event() -> String {
    use Ty::*;
    object(
        "maglev::EventV1",
        "Something that happened in a service: service_start (a = core, sched 1 FIFO / 0 other, priority, mlocked; value = pid), service_stop, deadline_miss, safe_state_enter, safe_state_exit, controller_lost, overrun (a[0] = periods skipped), rt_refused (a[0]: 1 affinity, 2 FIFO, 3 mlockall, 4 slack).",
        &[
            ("service", Str, "plant, controller or logger"),
            ("kind", Str, "event kind"),
            ("tick", Int, "control tick concerned"),
            ("sim_time_ns", Int, "simulated time of that tick, ns"),
            (
                "publish_time_ns",
                Int,
                "host CLOCK_MONOTONIC at publish, ns",
            ),
            ("value", Num, "kind-specific value"),
            ("a", Ints(4), "kind-specific integers"),
        ],
    )
}
