//! @NAME@: a maglev-rt controller of the cone machine (written by `maglev new
//! controller`): a PD law per axis in forces and torques with the rotor's weight
//! added to Fz; `MachineView` turns the wrench into currents.

use maglev_sdk::prelude::*;

/// Stiffness per axis: N/m for x, y, z; N·m/rad for θx, θy.
const KP: [f64; 5] = [160e3, 160e3, 160e3, 25e3, 25e3];
/// Damping per axis: N·s/m, N·m·s/rad.
const KD: [f64; 5] = [3e3, 3e3, 3e3, 400.0, 400.0];
/// Cut-off of the velocity filter, Hz.
const VELOCITY_FILTER_HZ: f64 = 1000.0;

struct Law {
    machine: MachineView,
    dt: f64,
    alpha: f64,
    previous: Option<[f64; 5]>,
    velocity: [f64; 5],
}

impl Controller for Law {
    fn step(&mut self, frame: &SensorFrame) -> ActuatorCommand {
        let pose = self.machine.pose(frame);
        let previous = self.previous.replace(pose).unwrap_or(pose);
        let mut wrench = [0.0; 5];
        for i in 0..5 {
            let raw = (pose[i] - previous[i]) / self.dt;
            self.velocity[i] += self.alpha * (raw - self.velocity[i]);
            wrench[i] = -KP[i] * pose[i] - KD[i] * self.velocity[i];
        }
        wrench[2] += self.machine.weight_n();
        self.machine.currents(&wrench).command(1, 0)
    }

    fn reset(&mut self) {
        self.previous = None;
        self.velocity = [0.0; 5];
    }

    fn name(&self) -> &str {
        "@NAME@"
    }
}

fn main() -> std::process::ExitCode {
    serve(|setup| {
        let c = setup.controller;
        let dt = 1.0 / c.rate_hz;
        Ok(Law {
            machine: MachineView::new(&c.nominal, c.allocation, c.current_limit_a)?,
            dt,
            alpha: dt / (dt + 1.0 / (std::f64::consts::TAU * VELOCITY_FILTER_HZ)),
            previous: None,
            velocity: [0.0; 5],
        })
    })
}
