//! The MB motor as a [`PlantModel`]: its wire types
//! (`maglev_types::mb`), the actuator's limit check, stale ticks, and contact (the
//! rotor reaching the radial clearance) for the one plant service loop.

use maglev_types::mb::{MbDamperCommand, MbPlantTruth, MbSensorFrame};
use maglev_types::{
    MAX_EXCURSIONS, MbMotorMachine, PLANT_FLAG_OUT_OF_LIMITS, PLANT_FLAG_SAFE_STATE,
};

use super::{MbMotor, MbMotorConfig};
use crate::ModelError;
use crate::model::{CommandCheck, PlantModel};
use crate::touchdown::ContactStats;

/// The MB motor plant: [`MbMotor`] behind the machine-independent interface.
#[derive(Debug, Clone)]
pub struct MbPlant {
    motor: MbMotor,
    stale_ticks: u64,
    command_tick: u64,
    contact: ContactStats,
}

impl MbPlant {
    /// The model inside.
    pub fn motor(&self) -> &MbMotor {
        &self.motor
    }
}

impl crate::registry::MachineModel for maglev_types::MbMotorMachine {
    type Model = MbPlant;
}

impl PlantModel for MbPlant {
    type Machine = MbMotorMachine;
    type Config = MbMotorConfig;

    fn new(cfg: &MbMotorConfig, seed: u64) -> Result<Self, ModelError> {
        Ok(MbPlant {
            motor: MbMotor::new(cfg, seed)?,
            stale_ticks: 0,
            command_tick: u64::MAX,
            contact: ContactStats::default(),
        })
    }
    fn config(&self) -> &MbMotorConfig {
        self.motor.config()
    }
    fn period_s(&self) -> f64 {
        self.motor.period_s()
    }
    #[inline]
    fn tick(&self) -> u64 {
        self.motor.tick()
    }
    #[inline]
    fn sense(&mut self) -> MbSensorFrame {
        let s = self.motor.sense();
        MbSensorFrame {
            tick: s.tick,
            sim_time_ns: (s.time_s * 1e9).round() as u64,
            publish_time_ns: 0,
            probes_m: s.probes_m,
            rotor_speed_rad_s: s.spin_rad_s,
        }
    }
    #[inline]
    fn check(&self, cmd: &MbDamperCommand) -> CommandCheck<MbDamperCommand> {
        let [fx, fy] = cmd.damper_force_n;
        if !(fx.is_finite() && fy.is_finite()) {
            return CommandCheck::NonFinite;
        }
        let limit = self.motor.config().actuator.force_limit_n;
        let mag = fx.hypot(fy);
        if mag <= limit * (1.0 + 1e-12) {
            return CommandCheck::Valid;
        }
        let k = limit / mag;
        let mut out = *cmd;
        out.damper_force_n = [fx * k, fy * k];
        CommandCheck::Clamped(out, mag)
    }
    #[inline]
    fn apply(&mut self, cmd: &MbDamperCommand) -> bool {
        self.command_tick = cmd.tick;
        let finite = cmd.damper_force_n.iter().all(|v| v.is_finite());
        self.motor.apply(cmd.damper_force_n);
        finite
    }
    #[inline]
    fn apply_safe_state(&mut self) {
        self.motor.apply_safe_state();
        self.stale_ticks += 1;
    }
    #[inline]
    fn count_stale(&mut self) {
        self.stale_ticks += 1;
    }
    #[inline]
    fn stale_ticks(&self) -> u64 {
        self.stale_ticks
    }
    #[inline]
    fn advance(&mut self) {
        self.motor.advance();
        let touching = self.motor.touching();
        if touching {
            if !self.contact.in_contact {
                self.contact.contacts += 1;
            }
            self.contact.contact_ticks += 1;
        }
        self.contact.in_contact = touching;
    }
    fn truth(&self) -> MbPlantTruth {
        let t = self.motor.truth();
        let mut flags = 0;
        if t.safe_state {
            flags |= PLANT_FLAG_SAFE_STATE;
        }
        if !self.motor.within_limits() {
            flags |= PLANT_FLAG_OUT_OF_LIMITS;
        }
        MbPlantTruth {
            tick: t.tick,
            sim_time_ns: (t.time_s * 1e9).round() as u64,
            publish_time_ns: 0,
            command_tick: self.command_tick,
            position_m: t.position_m,
            velocity_m_s: t.velocity_m_s,
            orientation_wxyz: t.orientation_wxyz,
            angular_velocity_rad_s: t.angular_velocity_rad_s,
            tilt_rad: t.tilt_rad,
            rotor_angle_rad: t.spin_angle_rad,
            rotor_speed_rad_s: t.spin_rad_s,
            speed_reference_rad_s: t.spin_ref_rad_s,
            drive_torque_nm: t.drive_torque_nm,
            bearing_axis_m: [
                t.upper_bearing_m[0],
                t.upper_bearing_m[1],
                t.lower_bearing_m[0],
                t.lower_bearing_m[1],
            ],
            runout_m: t.runout_m,
            pivot_normal_n: t.pivot_normal_n,
            pivot_friction_n: t.pivot_friction_n,
            bearing_force_n: t.bearing_force_n,
            bearing_damping_force_n: t.bearing_damping_force_n,
            magnetic_damper_force_n: t.damper_force_n,
            actuator_force_n: t.actuator_force_n,
            unbalance_force_n: t.unbalance_force_n,
            impulse_force_n: t.impulse_force_n,
            stale_ticks: self.stale_ticks,
            flags,
            reserved: 0,
        }
    }
    #[inline]
    fn truth_excursions(t: &MbPlantTruth) -> [f64; MAX_EXCURSIONS] {
        [t.runout_m, t.position_m[0].hypot(t.position_m[1]), 0.0, 0.0]
    }
    fn limits_of(cfg: &MbMotorConfig) -> [f64; MAX_EXCURSIONS] {
        [
            cfg.runout_limit_m,
            cfg.bearings.clearance_m,
            f64::INFINITY,
            f64::INFINITY,
        ]
    }
    #[inline]
    fn contact(&self) -> ContactStats {
        self.contact
    }
    #[inline]
    fn levitated(&self, within_m: f64) -> bool {
        !self.contact.in_contact && self.motor.runout_m() <= within_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use maglev_types::Described;

    #[test]
    fn the_wire_types_carry_the_model() {
        let mut cfg = MbMotorConfig::default();
        cfg.impulse.enabled = true;
        let mut p = MbPlant::new(&cfg, 1).unwrap();
        for _ in 0..200 {
            let f = p.sense();
            assert!(f.all_finite());
            assert_eq!(f.tick, p.tick());
            p.apply_safe_state();
            p.advance();
        }
        let t = p.truth();
        assert_eq!(t.tick, 200);
        assert_eq!(t.stale_ticks, 200);
        assert_eq!(t.flags & PLANT_FLAG_SAFE_STATE, PLANT_FLAG_SAFE_STATE);
        assert!(t.runout_m > 1e-6, "the impulse at 10 ms moved the rotor");
        let ex = MbPlant::truth_excursions(&t);
        assert_eq!(ex[0], t.runout_m);
        assert!(t.all_finite());
    }

    #[test]
    fn commands_beyond_the_force_limit_are_scaled_and_nan_is_rejected() {
        let p = MbPlant::new(&MbMotorConfig::default(), 1).unwrap();
        let cmd = |f: [f64; 2]| MbDamperCommand {
            damper_force_n: f,
            ..MbDamperCommand::default()
        };
        assert_eq!(p.check(&cmd([0.1, 0.2])), CommandCheck::Valid);
        assert_eq!(p.check(&cmd([f64::NAN, 0.0])), CommandCheck::NonFinite);
        match p.check(&cmd([3.0, 4.0])) {
            CommandCheck::Clamped(c, peak) => {
                assert_eq!(peak, 5.0);
                let m = c.damper_force_n[0].hypot(c.damper_force_n[1]);
                assert!((m - 0.5).abs() < 1e-12, "{m}");
            }
            other => panic!("{other:?}"),
        }
    }
}
