//! The closed loop in one process: plant, controller, zero-order hold, in lockstep.
//!
//! Per control tick `k`: the plant samples its sensors at `k·T`, the controller
//! answers, the plant applies the answer at once and integrates to `(k+1)·T` with
//! its RK4 substeps. This is exactly the `lockstep` timing of the multi-process run,
//! so both give the same trajectory digest for a seed.

use std::time::Instant;

use maglev_controller::BuiltinController;
use maglev_controller::{
    Controller, ControllerConfig, ControllerError, ControllerInternals, PidController,
};
use maglev_model::model::{Command, Sensor, Truth};
use maglev_model::registry::MachineModel;
use maglev_model::{Kernel, ModelError, Plant, PlantConfig, PlantModel};
use maglev_types::{CanonicalBuf, Described};
use sha2::{Digest, Sha256};

/// Errors of a simulation run.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The plant could not be built.
    #[error(transparent)]
    Plant(#[from] ModelError),
    /// The controller could not be built.
    #[error(transparent)]
    Controller(#[from] ControllerError),
}

/// One recorded sample (a row of the CSV time series).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Simulated time, s.
    pub t: f64,
    /// True pose `[x, y, z, θx, θy]`, m and rad.
    pub pose: [f64; 5],
    /// Pose measured by the controller from the sensors, m and rad.
    pub measured: [f64; 5],
    /// Reference pose, m and rad.
    pub reference: [f64; 5],
    /// Controller's wrench reference `[Fx, Fy, Fz, τx, τy]`, N and N·m.
    pub wrench_ref: [f64; 5],
    /// Stator wrench actually produced `[Fx, Fy, Fz, τx, τy]`, N and N·m.
    pub wrench: [f64; 5],
    /// External disturbance `[Fx, Fy, Fz, τx, τy]`, N and N·m.
    pub disturbance: [f64; 5],
    /// Commanded lateral control currents, A.
    pub currents: [f64; 6],
    /// Commanded axial imbalance ΔI_P, A.
    pub axial_imbalance: f64,
    /// Rotor speed, rad/s.
    pub speed: f64,
    /// Resistive loss of the lateral control currents Σ ΔI², W/Ω.
    pub loss: f64,
}

/// CSV header matching [`Sample::write_csv`].
pub const CSV_HEADER: &str = "t_s,x_m,y_m,z_m,theta_x_rad,theta_y_rad,\
meas_x_m,meas_y_m,meas_z_m,meas_theta_x_rad,meas_theta_y_rad,\
ref_x_m,ref_y_m,ref_z_m,ref_theta_x_rad,ref_theta_y_rad,\
fx_ref_n,fy_ref_n,fz_ref_n,tx_ref_nm,ty_ref_nm,\
fx_n,fy_n,fz_n,tx_nm,ty_nm,\
dist_fx_n,dist_fy_n,dist_fz_n,dist_tx_nm,dist_ty_nm,\
i_a_u_a,i_b_u_a,i_c_u_a,i_a_l_a,i_b_l_a,i_c_l_a,delta_ip_a,speed_rad_s,loss_w_per_ohm";

impl Sample {
    /// Appends this sample as one CSV line.
    pub fn write_csv(&self, out: &mut String) {
        use std::fmt::Write;
        let _ = write!(out, "{:.6}", self.t);
        let groups: [&[f64]; 7] = [
            &self.pose,
            &self.measured,
            &self.reference,
            &self.wrench_ref,
            &self.wrench,
            &self.disturbance,
            &self.currents,
        ];
        for v in groups.iter().flat_map(|g| g.iter()) {
            let _ = write!(out, ",{v:e}");
        }
        let _ = writeln!(
            out,
            ",{:e},{:e},{:e}",
            self.axial_imbalance, self.speed, self.loss
        );
    }
}

/// Figures of one run, computed from every tick.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOutcome {
    /// Variant name.
    pub name: String,
    /// Control ticks simulated.
    pub ticks: u64,
    /// Control period, s.
    pub period_s: f64,
    /// Maximum radial CM displacement, m.
    pub max_radial_displacement_m: f64,
    /// Maximum tilt magnitude, rad.
    pub max_tilt_rad: f64,
    /// Maximum |z| of the CM, m.
    pub max_axial_displacement_m: f64,
    /// The stability verdict ([`maglev_model::stable`], the same as the plant
    /// service's and the run report's): all three maxima within the plant's limits,
    /// the state always finite, never on the touchdown bearings.
    pub within_limits: bool,
    /// True pose `[x, y, z, θx, θy]` at every tick (after the tick's integration).
    pub pose: Vec<[f64; 5]>,
    /// Resistive loss Σ ΔI² of the commanded lateral currents at every tick, W/Ω.
    pub loss: Vec<f64>,
    /// Decimated time series for CSV and plots.
    pub trace: Vec<Sample>,
    /// Ticks between two trace samples.
    pub trace_every: u64,
    /// SHA-256 of the canonical bytes of every truth sample, hex.
    pub digest: String,
    /// Wall-clock time of the loop, s.
    pub wall_s: f64,
}

impl RunOutcome {
    /// Simulated seconds per wall-clock second.
    pub fn realtime_factor(&self) -> f64 {
        self.ticks as f64 * self.period_s / self.wall_s.max(1e-12)
    }
}

/// Updates a digest with one truth sample (of any machine).
pub fn digest_truth<T: Described>(hasher: &mut Sha256, truth: &T) {
    hasher.update(CanonicalBuf::default().of(truth));
}

pub use maglev_controller::answer;

/// One control tick in one process, the kernel of every in-process loop: sense,
/// the controller's answer, the model's `check` and the hold rule ([`Kernel`]:
/// rejected, scaled down, held or the safe state, as the plant service does), the
/// zero-order hold, the integration to the next tick. The plant service runs the
/// same sequence with the command coming over iceoryx2. Returns the controller's
/// command as it answered (before the check).
#[inline]
pub fn step_once<M: PlantModel>(
    plant: &mut M,
    kernel: &mut Kernel<M>,
    controller: &mut dyn Controller<M::Machine>,
) -> (Sensor<M>, Command<M>, Truth<M>) {
    let frame = plant.sense();
    let cmd = answer(controller, &frame);
    kernel.apply_answer(plant, &cmd);
    plant.advance();
    (frame, cmd, plant.truth())
}

/// The in-process kernel of a loop with no `[run]` table (scenarios):
/// `safe_state_after_ticks` at its default.
pub fn default_kernel<M: PlantModel>() -> Kernel<M> {
    Kernel::new(maglev_runtime::config::DEFAULT_SAFE_STATE_AFTER_TICKS)
}

/// The lockstep trajectory digest computed on the fly, tick by tick, with no
/// per-tick storage: what a soak compares the plant service's digest with. The
/// machine's model and built-in controller, stepped by [`step_once`].
pub struct DigestReference<R: MachineModel + BuiltinController = maglev_types::Cone> {
    plant: R::Model,
    kernel: Kernel<R::Model>,
    controller: R::Builtin,
    hasher: Sha256,
    ticks: u64,
}

/// A [`DigestReference`] of any machine.
pub trait Digesting: Send {
    /// Runs ticks until `ticks` are done (nothing if already there).
    fn advance_to(&mut self, ticks: u64);
    /// Ticks done.
    fn ticks(&self) -> u64;
    /// The digest of the ticks done, lower-case hex.
    fn digest(&self) -> String;
}

impl<R: MachineModel + BuiltinController> DigestReference<R> {
    /// The built-in controller of `controller_cfg` on the plant of `plant_cfg`.
    pub fn new(
        plant_cfg: &<R::Model as PlantModel>::Config,
        controller_cfg: &R::Settings,
        seed: u64,
        safe_after: u64,
    ) -> anyhow::Result<Self> {
        Ok(DigestReference {
            plant: R::Model::new(plant_cfg, seed)?,
            kernel: Kernel::new(safe_after),
            controller: R::builtin(controller_cfg)?,
            hasher: Sha256::new(),
            ticks: 0,
        })
    }
}

impl<R: MachineModel + BuiltinController> Digesting for DigestReference<R>
where
    R::Model: Send,
{
    fn advance_to(&mut self, ticks: u64) {
        let mut buf = CanonicalBuf::default();
        while self.ticks < ticks {
            let (_, _, truth) = step_once(&mut self.plant, &mut self.kernel, &mut self.controller);
            self.hasher.update(buf.of(&truth));
            self.ticks += 1;
        }
    }

    fn ticks(&self) -> u64 {
        self.ticks
    }

    fn digest(&self) -> String {
        hex(&self.hasher.clone().finalize())
    }
}

/// Runs the closed loop for `ticks` control periods.
///
/// `trace_every` = 0 picks a decimation that keeps the trace under 50 000 samples.
pub fn run_closed_loop(
    name: &str,
    plant_cfg: &PlantConfig,
    controller_cfg: &ControllerConfig,
    seed: u64,
    ticks: u64,
    trace_every: u64,
) -> Result<RunOutcome, SimError> {
    let mut controller = PidController::new(controller_cfg)?;
    run_closed_loop_with(name, plant_cfg, &mut controller, seed, ticks, trace_every)
}

/// [`run_closed_loop`] with any [`Controller`]: the plant and the controller in one
/// process, the command applied at once (what lockstep mode reproduces across
/// processes). A controller without internals leaves the trace's measured pose,
/// reference and wrench reference as NaN.
pub fn run_closed_loop_with(
    name: &str,
    plant_cfg: &PlantConfig,
    controller: &mut dyn Controller,
    seed: u64,
    ticks: u64,
    trace_every: u64,
) -> Result<RunOutcome, SimError> {
    let mut plant = Plant::new(plant_cfg, seed)?;
    let mut kernel = default_kernel::<Plant>();
    let trace_every = if trace_every == 0 {
        ticks.div_ceil(50_000).max(1)
    } else {
        trace_every
    };
    let cap = usize::try_from(ticks).unwrap_or(usize::MAX);
    let mut pose = Vec::with_capacity(cap);
    let mut loss = Vec::with_capacity(cap);
    let mut trace = Vec::with_capacity(cap / trace_every as usize + 1);
    let mut hasher = Sha256::new();
    // The limits are checked over the whole run, initial state included.
    let mut maxima = maglev_model::Maxima::of(&plant);
    let mut non_finite = false;
    let start = Instant::now();
    for _ in 0..ticks {
        let (frame, cmd, truth) = step_once(&mut plant, &mut kernel, controller);
        digest_truth(&mut hasher, &truth);
        let p = truth.position_m;
        let th = truth.tilt_rad;
        // NaN wins: a trajectory that went non-finite has no finite maximum.
        maxima.include(maglev_model::Maxima::of(&plant));
        if !maglev_model::truth_is_finite(&truth) {
            non_finite = true;
            maxima.poison();
        }
        let sq: f64 = cmd.control_currents_a.iter().map(|i| i * i).sum();
        pose.push([p[0], p[1], p[2], th[0], th[1]]);
        loss.push(sq);
        if frame.tick % trace_every == 0 {
            let int = controller
                .internals()
                .copied()
                .unwrap_or(ControllerInternals {
                    measured: [f64::NAN; 5],
                    reference: [f64::NAN; 5],
                    wrench_ref: [f64::NAN; 5],
                });
            let (f, tq, d, dt) = (
                truth.stator_force_n,
                truth.stator_torque_nm,
                truth.disturbance_force_n,
                truth.disturbance_torque_nm,
            );
            trace.push(Sample {
                t: truth.sim_time_ns as f64 * 1e-9,
                pose: [p[0], p[1], p[2], th[0], th[1]],
                measured: int.measured,
                reference: int.reference,
                wrench_ref: int.wrench_ref,
                wrench: [f[0], f[1], f[2], tq[0], tq[1]],
                disturbance: [d[0], d[1], d[2], dt[0], dt[1]],
                currents: cmd.control_currents_a,
                axial_imbalance: cmd.axial_imbalance_a,
                speed: truth.rotor_speed_rad_s,
                loss: sq,
            });
        }
    }
    let wall_s = start.elapsed().as_secs_f64();
    Ok(RunOutcome {
        name: name.to_string(),
        ticks,
        period_s: plant_cfg.period_s(),
        max_radial_displacement_m: maxima.values[0],
        max_tilt_rad: maxima.values[1],
        max_axial_displacement_m: maxima.values[2],
        within_limits: maglev_model::stable(
            &Plant::limits_of(plant_cfg),
            &maxima,
            non_finite,
            plant.contact().contacts,
        ),
        pose,
        loss,
        trace,
        trace_every,
        digest: hex(&hasher.finalize()),
        wall_s,
    })
}

/// Lower-case hex of bytes.
pub fn hex(bytes: &[u8]) -> String {
    use std::fmt::Write;
    bytes
        .iter()
        .fold(String::with_capacity(2 * bytes.len()), |mut s, b| {
            let _ = write!(s, "{b:02x}");
            s
        })
}
