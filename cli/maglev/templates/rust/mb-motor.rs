//! @NAME@: a maglev-rt controller of the MB motor (written by `maglev new
//! controller`): velocity feedback to the active radial damper. The rotor axis
//! at the actuator plane from the two probe planes, differentiated, low-passed,
//! and the force is -gain * velocity within the force limit; gain, cut-off,
//! planes and limit from the run config's `[controller]` table.

use maglev_sdk::prelude::*;

struct Law {
    cfg: MbControllerConfig,
    dt: f64,
    alpha: f64,
    last: Option<[f64; 2]>,
    velocity: [f64; 2],
}

impl Controller<MbMotorMachine> for Law {
    fn step(&mut self, frame: &MbSensorFrame) -> MbDamperCommand {
        let p = frame.probes_m;
        let ls = self.cfg.probe_offset_m;
        let wu = (self.cfg.actuator_offset_m + ls) / (2.0 * ls);
        let x = [wu * p[0] + (1.0 - wu) * p[2], wu * p[1] + (1.0 - wu) * p[3]];
        if let Some(last) = self.last.replace(x) {
            for i in 0..2 {
                let raw = (x[i] - last[i]) / self.dt;
                self.velocity[i] += self.alpha * (raw - self.velocity[i]);
            }
        }
        let mut f = self.velocity.map(|v| -self.cfg.gain_n_s_m * v);
        let mag = f[0].hypot(f[1]);
        let mut cmd = MbDamperCommand {
            controller_id: 1,
            ..MbDamperCommand::default()
        };
        if mag > self.cfg.force_limit_n {
            f = f.map(|v| v * self.cfg.force_limit_n / mag);
            cmd.status = status::SATURATED;
        }
        cmd.damper_force_n = f;
        cmd
    }

    fn reset(&mut self) {
        self.last = None;
        self.velocity = [0.0; 2];
    }

    fn name(&self) -> &str {
        "@NAME@"
    }
}

fn main() -> std::process::ExitCode {
    serve_machine::<MbMotorMachine, MbControllerConfig, _, _>(|setup| {
        let cfg = *setup.controller;
        let dt = 1.0 / cfg.rate_hz;
        Ok(Law {
            cfg,
            dt,
            alpha: 1.0 - (-std::f64::consts::TAU * cfg.cutoff_hz * dt).exp(),
            last: None,
            velocity: [0.0; 2],
        })
    })
}
