//! Scenarios of the MB motor (`machine = "mb-motor"` in the scenario file): the
//! seed's impulse method and a run-up through the critical speed, run in one
//! process through the same tick kernel as every loop ([`crate::closed_loop::step_once`]).
//!
//! ```toml
//! machine = "mb-motor"
//! name = "mb-impulse"
//! description = "…"
//! duration_s = 0.51           # simulated length (of `maglev run` too)
//! seed = 1
//!
//! [analysis]
//! kind = "impulse"            # impulse | runup
//! controller = false          # impulse: the built-in velocity feedback answers
//!
//! [plant]                     # any MbMotorConfig field (maglev-plant mb_motor)
//! [controller]                # any MbControllerConfig field (maglev-controller mb)
//! ```
//!
//! Impulse: the response is the world X of the rotor axis at the upper bearing
//! plane (noise-free, from the truth) after the pulse; natural frequency and
//! damping ratio from the logarithmic decrement over the first four cycles
//! (`mb_motor::analysis::log_decrement`). Run-up: the spin speed at the largest
//! run-out during the ramp (`critical_speed_rpm`), and the largest run-out over
//! the last second at the final speed (`max_runout_m`, peak).

use std::path::Path;

use anyhow::{Context, Result};
use maglev_controller::Controller;
use maglev_controller::mb::{MbControllerConfig, MbVelocityFeedback};
use maglev_model::PlantModel;
use maglev_model::mb_motor::analysis::{RUNUP_MEASURE_S, log_decrement};
use maglev_model::mb_motor::{MbMotorConfig, MbPlant};
use maglev_types::MbMotorMachine;
use maglev_types::mb::{MbDamperCommand, MbSensorFrame};
use serde::Deserialize;
use serde::Serialize;
use toml::Table;

use super::ScenarioError;

/// What an MB scenario measures.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum MbAnalysis {
    /// The seed's impulse method: natural frequency and damping ratio.
    Impulse {
        /// Whether the built-in velocity feedback answers (else the machine is
        /// passive: zero actuator force).
        #[serde(default)]
        controller: bool,
    },
    /// A run-up from rest through the critical speed to the final speed.
    Runup,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMbScenario {
    #[allow(dead_code)]
    machine: maglev_types::MachineKind,
    name: String,
    #[serde(default)]
    description: String,
    duration_s: maglev_runtime::config::Seconds,
    #[serde(default = "one")]
    seed: u64,
    analysis: MbAnalysis,
    #[serde(default)]
    plant: Table,
    #[serde(default)]
    controller: Table,
}

fn one() -> u64 {
    1
}

/// A loaded MB scenario.
#[derive(Debug, Clone)]
pub struct MbScenario {
    /// Name.
    pub name: String,
    /// One line.
    pub description: String,
    /// Simulated length, s.
    pub duration_s: f64,
    /// Default seed.
    pub seed: u64,
    /// What it measures.
    pub analysis: MbAnalysis,
    /// The plant.
    pub plant: MbMotorConfig,
    /// The built-in controller's settings.
    pub controller: MbControllerConfig,
}

fn invalid(path: &Path, message: String) -> ScenarioError {
    ScenarioError::Invalid {
        path: path.to_path_buf(),
        message,
    }
}

impl MbScenario {
    /// Loads and checks an MB scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let raw: RawMbScenario = toml::from_str(&text).map_err(|e| invalid(path, e.to_string()))?;
        let plant: MbMotorConfig = toml::Value::Table(raw.plant)
            .try_into()
            .map_err(|e| invalid(path, format!("plant: {e}")))?;
        let controller: MbControllerConfig = toml::Value::Table(raw.controller)
            .try_into()
            .map_err(|e| invalid(path, format!("controller: {e}")))?;
        let mut bad = maglev_runtime::validate::check(&plant, "plant");
        bad.extend(maglev_runtime::validate::check(&controller, "controller"));
        if !bad.is_empty() {
            let lines: Vec<String> = bad.iter().map(ToString::to_string).collect();
            return Err(invalid(path, lines.join("; ")));
        }
        let d = maglev_runtime::config::check_duration_s("`duration_s`", raw.duration_s.0)
            .map_err(|e| invalid(path, e))?;
        if (plant.control_rate_hz - controller.rate_hz).abs() > 1e-9 {
            return Err(invalid(
                path,
                format!(
                    "plant control_rate_hz {} differs from controller rate_hz {}",
                    plant.control_rate_hz, controller.rate_hz
                ),
            ));
        }
        Ok(MbScenario {
            name: raw.name,
            description: raw.description,
            duration_s: d,
            seed: raw.seed,
            analysis: raw.analysis,
            plant,
            controller,
        })
    }
}

/// `[plant]` and `[controller]` of an MB scenario file for `maglev run` (an MB
/// scenario has one run: `variant` must be unset).
pub fn variant_tables(path: &Path, variant: Option<&str>) -> Result<(Table, Table), ScenarioError> {
    if let Some(v) = variant {
        return Err(invalid(
            path,
            format!("an mb-motor scenario has no variants (asked for `{v}`)"),
        ));
    }
    let s = MbScenario::load(path)?;
    let table = |v: toml::Value| match v {
        toml::Value::Table(t) => Ok(t),
        _ => Err(invalid(path, "did not serialise to a table".into())),
    };
    let p = toml::Value::try_from(s.plant).map_err(|e| invalid(path, e.to_string()))?;
    let c = toml::Value::try_from(s.controller).map_err(|e| invalid(path, e.to_string()))?;
    Ok((table(p)?, table(c)?))
}

/// The MB machine without a controller: zero actuator force every tick.
struct Passive;

impl Controller<MbMotorMachine> for Passive {
    fn step(&mut self, _frame: &MbSensorFrame) -> MbDamperCommand {
        MbDamperCommand::default()
    }
    fn name(&self) -> &str {
        "passive (zero force)"
    }
}

/// What one MB scenario run gave.
#[derive(Debug, Clone, PartialEq)]
pub struct MbOutcome {
    /// The metrics (`maglev simulate --json`, `metrics.json`).
    pub metrics: MbMetrics,
    /// `(t s, x m)` of the response (impulse) or `(rpm, run-out m)` (run-up).
    pub trace: Vec<(f64, f64)>,
}

/// An MB motor scenario's metrics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MbMetrics {
    /// The scenario's name.
    pub scenario: String,
    /// `mb-motor`.
    pub machine: &'static str,
    /// The seed of every random source.
    pub seed: u64,
    /// Simulated time, s.
    pub simulated_s: f64,
    /// Largest radial displacement of the CM, m.
    pub max_radial_displacement_m: f64,
    /// Whether the rotor stayed within every limit.
    pub within_limits: bool,
    /// The analysis' figures.
    #[serde(flatten)]
    pub analysis: MbAnalysisMetrics,
    /// The trajectory digest (SHA-256 of every truth sample's canonical bytes).
    pub digest: String,
    /// Passive impulse scenarios with `--out`: the damping ratio against the
    /// impulse (the pivot's friction makes it depend on the amplitude).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub damping_vs_impulse: Option<Vec<maglev_model::mb_motor::DampingPoint>>,
}

/// What an MB scenario's analysis measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum MbAnalysisMetrics {
    /// The impulse method.
    Impulse {
        /// Largest run-out, m.
        max_runout_m: f64,
        /// Undamped natural frequency by log decrement, Hz.
        natural_frequency_hz: f64,
        /// Damping ratio by log decrement, 1.
        damping_ratio: f64,
        /// `velocity feedback` or `none`.
        controller: &'static str,
        /// Whether the magnetic damper is fitted.
        magnetic_damper: bool,
        /// The impulse, N·s.
        impulse_n_s: f64,
        /// The seed document's natural frequency, Hz.
        seed_natural_frequency_hz: f64,
        /// The seed document's damping ratio (with or without the damper), 1.
        seed_damping_ratio: f64,
    },
    /// The run-up through the critical speed.
    Runup {
        /// Speed at the largest run-out, rpm.
        critical_speed_rpm: f64,
        /// Largest run-out, m.
        peak_runout_m: f64,
        /// Largest run-out over the last stretch at rated speed, m.
        max_runout_m: f64,
        /// Largest run-out of the whole run (the plant's maximum), m.
        max_runout_run_m: f64,
        /// Speed ramp, rpm/s.
        ramp_rpm_per_s: f64,
        /// Rated speed, rpm.
        rated_rpm: f64,
        /// The seed document's critical speed, rpm.
        seed_critical_speed_rpm: f64,
        /// The seed document's run-out target, m.
        seed_max_runout_m: f64,
    },
}

/// Runs the scenario in one process with `seed` for `duration_s` (default: the
/// scenario's).
pub fn run(s: &MbScenario, seed: u64, duration_s: Option<f64>) -> Result<MbOutcome> {
    let mut controller: Box<dyn Controller<MbMotorMachine>> = match s.analysis {
        MbAnalysis::Impulse { controller: true } => {
            Box::new(MbVelocityFeedback::new(&s.controller).context("building the controller")?)
        }
        _ => Box::new(Passive),
    };
    run_with(s, seed, duration_s, controller.as_mut())
}

/// [`run`] with any controller of the MB motor (`maglev evaluate`: the built-in,
/// or a controller process); the analysis is the scenario's.
pub fn run_with(
    s: &MbScenario,
    seed: u64,
    duration_s: Option<f64>,
    controller: &mut dyn Controller<MbMotorMachine>,
) -> Result<MbOutcome> {
    let duration = duration_s.unwrap_or(s.duration_s);
    let mut plant = MbPlant::new(&s.plant, seed).context("building the MB motor")?;
    let dt = plant.period_s();
    let ticks = (duration / dt).round() as u64;
    let mut hasher = <sha2::Sha256 as sha2::Digest>::new();
    let mut maxima = maglev_model::Maxima::of(&plant);
    let mut non_finite = false;
    let pulse_end = s.plant.impulse.at_s + s.plant.impulse.duration_s;
    let ramp_s = if s.plant.drive.ramp_rpm_per_s > 0.0 {
        (s.plant.drive.speed_rpm - s.plant.drive.start_rpm).abs() / s.plant.drive.ramp_rpm_per_s
    } else {
        0.0
    };
    let mut after = Vec::with_capacity(ticks as usize);
    let mut trace = Vec::with_capacity(ticks as usize);
    let (mut crit, mut peak, mut at_speed) = (f64::NAN, 0.0f64, 0.0f64);
    let mut kernel = crate::closed_loop::default_kernel::<MbPlant>();
    for _ in 0..ticks {
        let (_, _, truth) = crate::closed_loop::step_once(&mut plant, &mut kernel, controller);
        crate::closed_loop::digest_truth(&mut hasher, &truth);
        maxima.include(maglev_model::Maxima::of_truth::<MbPlant>(&truth));
        non_finite |= !maglev_types::Described::all_finite(&truth);
        let t = truth.sim_time_ns as f64 * 1e-9;
        match s.analysis {
            MbAnalysis::Impulse { .. } => {
                let x = truth.bearing_axis_m[0];
                trace.push((t, x));
                if t >= pulse_end {
                    after.push(x);
                }
            }
            MbAnalysis::Runup => {
                let rpm = truth.rotor_speed_rad_s * 60.0 / std::f64::consts::TAU;
                trace.push((rpm, truth.runout_m));
                if t <= ramp_s && truth.runout_m > peak {
                    peak = truth.runout_m;
                    crit = rpm;
                }
                if t >= duration - RUNUP_MEASURE_S {
                    at_speed = at_speed.max(truth.runout_m);
                }
            }
        }
    }
    let limits = MbPlant::limits_of(&s.plant);
    let stable = maglev_model::stable(&limits, &maxima, non_finite, plant.contact().contacts);
    let analysis = match s.analysis {
        MbAnalysis::Impulse { controller } => {
            let (f, z) = log_decrement(&after, dt).unwrap_or((f64::NAN, f64::NAN));
            MbAnalysisMetrics::Impulse {
                max_runout_m: maxima.values[0],
                natural_frequency_hz: f,
                damping_ratio: z,
                controller: if controller {
                    "velocity feedback"
                } else {
                    "none"
                },
                magnetic_damper: s.plant.damper.enabled,
                impulse_n_s: s.plant.impulse.impulse_n_s,
                seed_natural_frequency_hz: 22.0,
                seed_damping_ratio: if s.plant.damper.enabled {
                    0.1401
                } else {
                    0.0655
                },
            }
        }
        MbAnalysis::Runup => MbAnalysisMetrics::Runup {
            critical_speed_rpm: crit,
            peak_runout_m: peak,
            max_runout_m: at_speed,
            max_runout_run_m: maxima.values[0],
            ramp_rpm_per_s: s.plant.drive.ramp_rpm_per_s,
            rated_rpm: s.plant.drive.speed_rpm,
            seed_critical_speed_rpm: 1305.0,
            seed_max_runout_m: 7.5e-5,
        },
    };
    let metrics = MbMetrics {
        scenario: s.name.clone(),
        machine: "mb-motor",
        seed,
        simulated_s: ticks as f64 * dt,
        max_radial_displacement_m: maxima.values[1],
        within_limits: stable,
        analysis,
        digest: crate::closed_loop::hex(&sha2::Digest::finalize(hasher)),
        damping_vs_impulse: None,
    };
    let step = (trace.len() / 10_000).max(1);
    Ok(MbOutcome {
        metrics,
        trace: trace.into_iter().step_by(step).collect(),
    })
}
