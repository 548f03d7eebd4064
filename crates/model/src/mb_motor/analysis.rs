//! Experiments on the MB motor and their estimators: the seed's impulse method
//! (natural frequency and damping ratio by logarithmic decrement, with or without
//! an active damper), its amplitude dependence, and the run-up through the
//! critical speed. These allocate (traces); they are not for the real-time loop.

use super::config::{MbMotorConfig, RATED_RPM};
use super::model::{MbMotor, rad_s_to_rpm};
use crate::ModelError;

/// Positive peaks the log decrement uses: the first five, i.e. four cycles.
pub const DECREMENT_PEAKS: usize = 5;

/// How long the impulse response is recorded after the pulse starts, s (11 cycles
/// at 22 Hz).
pub const IMPULSE_WINDOW_S: f64 = 0.5;

/// Seed of the probe noise in the experiments (fixed, so that they are
/// reproducible).
pub const EXPERIMENT_SEED: u64 = 0x4d42;

/// Longest trace an experiment returns (longer ones are decimated).
pub const MAX_TRACE_POINTS: usize = 10_000;

/// Hysteresis of [`extrema`], as a fraction of the record's range (max − min): a
/// turn of the signal smaller than this is not an extremum.
pub const EXTREMUM_HYSTERESIS: f64 = 0.01;

/// The extrema of `samples` (sampled every `dt` s) as `(time s, value)`,
/// alternating maxima and minima, found with hysteresis (an extremum is confirmed
/// once the signal has turned back by [`EXTREMUM_HYSTERESIS`] of the record's
/// range, so slow offsets and small wiggles do not matter) and refined by a parabola
/// through the extreme sample and its neighbours. Extrema at the first or last
/// sample are incomplete and dropped.
pub fn extrema(samples: &[f64], dt: f64) -> Vec<(f64, f64)> {
    let (lo, hi) = samples
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(*v), b.max(*v))
        });
    let delta = EXTREMUM_HYSTERESIS * (hi - lo);
    let mut out = Vec::new();
    if delta.is_nan() || delta <= 0.0 {
        return out;
    }
    let n = samples.len();
    let refine = |i: usize| {
        let (y0, y1, y2) = (samples[i - 1], samples[i], samples[i + 1]);
        let den = y0 - 2.0 * y1 + y2;
        let d = if den != 0.0 {
            (0.5 * (y0 - y2) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        ((i as f64 + d) * dt, y1 - 0.25 * (y0 - y2) * d)
    };
    // None: direction unknown yet; Some(true): looking for a maximum.
    let mut rising: Option<bool> = None;
    let (mut imax, mut imin) = (0, 0);
    for i in 1..n {
        let v = samples[i];
        if v > samples[imax] {
            imax = i;
        }
        if v < samples[imin] {
            imin = i;
        }
        match rising {
            None => {
                if v > samples[imin] + delta {
                    if imin > 0 {
                        out.push(refine(imin));
                    }
                    rising = Some(true);
                    imax = i;
                } else if v < samples[imax] - delta {
                    if imax > 0 {
                        out.push(refine(imax));
                    }
                    rising = Some(false);
                    imin = i;
                }
            }
            Some(true) => {
                if v < samples[imax] - delta {
                    if imax > 0 {
                        out.push(refine(imax));
                    }
                    rising = Some(false);
                    imin = i;
                }
            }
            Some(false) => {
                if v > samples[imin] + delta {
                    if imin > 0 {
                        out.push(refine(imin));
                    }
                    rising = Some(true);
                    imax = i;
                }
            }
        }
    }
    out
}

/// Natural frequency (Hz) and damping ratio of a free decay sampled every `dt` s,
/// by logarithmic decrement over the first [`DECREMENT_PEAKS`] positive peaks
/// (the maxima of [`extrema`]: four cycles). The amplitude of cycle i is half the
/// swing from its peak to the following trough, `A_i = (x_i − x_i⁻)/2`, which
/// cancels a slowly varying offset (the pivot's friction leaves the rotor's rest
/// point off centre, and it creeps back) and is proportional to the peak for a
/// centred decay:
/// `δ = ln(A1/A5)/4`, `ζ = δ/√(4π² + δ²)`. The damped period is the mean spacing of
/// the five positive peaks, converted to the undamped natural frequency with
/// `f_n = f_d/√(1 − ζ²)`. `None` with fewer peaks and troughs.
pub fn log_decrement(samples: &[f64], dt: f64) -> Option<(f64, f64)> {
    if !(dt > 0.0 && dt.is_finite()) {
        return None;
    }
    let ext = extrema(samples, dt);
    // (time, amplitude) of each positive peak followed by a trough.
    let cycles: Vec<(f64, f64)> = ext
        .windows(2)
        .filter(|w| w[0].1 > w[1].1)
        .map(|w| (w[0].0, 0.5 * (w[0].1 - w[1].1)))
        .take(DECREMENT_PEAKS)
        .collect();
    if cycles.len() < DECREMENT_PEAKS {
        return None;
    }
    let (t1, a1) = cycles[0];
    let (tn, an) = cycles[DECREMENT_PEAKS - 1];
    let n = (DECREMENT_PEAKS - 1) as f64;
    if !(a1 > 0.0 && an > 0.0 && tn > t1) {
        return None;
    }
    let delta = (a1 / an).ln() / n;
    let zeta = delta / (4.0 * std::f64::consts::PI.powi(2) + delta * delta).sqrt();
    let fd = n / (tn - t1);
    Some((fd / (1.0 - zeta * zeta).sqrt(), zeta))
}

/// What an impulse test measured.
#[derive(Debug, Clone, PartialEq)]
pub struct ImpulseResult {
    /// Undamped natural frequency from the log decrement, Hz (NaN when the record
    /// has fewer than five peaks each followed by a trough).
    pub natural_frequency_hz: f64,
    /// Damping ratio from the log decrement, 1 (NaN likewise).
    pub damping_ratio: f64,
    /// First positive peak of the response, m.
    pub first_peak_m: f64,
    /// `(time s, x m)` of the rotor axis at the upper probe plane (noise-free), from
    /// t = 0 to [`IMPULSE_WINDOW_S`] after the pulse, one point per control period.
    pub trace: Vec<(f64, f64)>,
}

/// The seed's impulse method on the machine of `cfg`: the rotor at rest (not
/// spinning, the drive holding 0 rpm: see [`MbMotorConfig::at_rest_with_impulse`]),
/// struck by `cfg.impulse` (forced on; the default is the documented impulse,
/// 3e-4 N·s over 1 ms along +X at the CM), the plant alone. The response is the
/// world X of the rotor axis at the upper probe plane (where an experimenter's probe
/// sees the largest signal), free of probe noise, analysed from the end of the pulse
/// by [`log_decrement`].
///
/// With `Some(damper)` an active damper (a control law: the controller crate's
/// velocity feedback, say) runs throughout: each control period it gets the
/// *noisy* probe readings `[x_upper, y_upper, x_lower, y_lower]` (m) and the
/// period (s) and returns the force `[Fx, Fy]` (N) pushed at the actuator plane.
pub fn impulse_test(
    cfg: &MbMotorConfig,
    mut damper: Option<&mut dyn FnMut([f64; 4], f64) -> [f64; 2]>,
) -> Result<ImpulseResult, ModelError> {
    let c = cfg.at_rest_with_impulse();
    let mut m = MbMotor::new(&c, EXPERIMENT_SEED)?;
    let dt = c.period_s();
    let end = c.impulse.at_s + IMPULSE_WINDOW_S;
    let pulse_end = c.impulse.at_s + c.impulse.duration_s;
    let ticks = (end / dt).ceil() as u64;
    let mut trace = Vec::with_capacity(ticks as usize + 1);
    let mut after = Vec::with_capacity(ticks as usize + 1);
    let mut record = |m: &MbMotor| {
        let t = m.truth();
        trace.push((t.time_s, t.probe_axis_m[0]));
        if t.time_s >= pulse_end {
            after.push(t.probe_axis_m[0]);
        }
    };
    record(&m);
    for _ in 0..ticks {
        let s = m.sense();
        match damper.as_mut() {
            Some(f) => {
                m.apply(f(s.probes_m, dt));
            }
            None => m.apply_safe_state(),
        }
        m.advance();
        record(&m);
    }
    let first_peak_m = extrema(&after, dt)
        .windows(2)
        .find(|w| w[0].1 > w[1].1)
        .map_or(f64::NAN, |w| w[0].1);
    let (natural_frequency_hz, damping_ratio) =
        log_decrement(&after, dt).unwrap_or((f64::NAN, f64::NAN));
    Ok(ImpulseResult {
        natural_frequency_hz,
        damping_ratio,
        first_peak_m,
        trace: decimate(trace),
    })
}

/// One point of [`damping_vs_impulse`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DampingPoint {
    /// The impulse, N·s.
    pub impulse_n_s: f64,
    /// First positive peak at the upper probe plane, m.
    pub first_peak_m: f64,
    /// Natural frequency, Hz.
    pub natural_frequency_hz: f64,
    /// Damping ratio, 1.
    pub damping_ratio: f64,
}

/// The impulse test of `cfg` (without active damping) at each impulse (N·s), to
/// plot how the pivot's Coulomb friction makes the measured damping depend on the
/// amplitude. In this model the dependence is weak up to ~100 µm (ζ 0.0652 to
/// 0.0656): the pivot slides only until the first peak, then sticks, and the rotor
/// rocks about it; at 180 µm first peak ζ drops to 0.061.
pub fn damping_vs_impulse(
    cfg: &MbMotorConfig,
    impulses: &[f64],
) -> Result<Vec<DampingPoint>, ModelError> {
    impulses
        .iter()
        .map(|&j| {
            let mut c = *cfg;
            c.impulse.impulse_n_s = j;
            let r = impulse_test(&c, None)?;
            Ok(DampingPoint {
                impulse_n_s: j,
                first_peak_m: r.first_peak_m,
                natural_frequency_hz: r.natural_frequency_hz,
                damping_ratio: r.damping_ratio,
            })
        })
        .collect()
}

/// How long [`runup`] holds the final speed, s; the last
/// [`RUNUP_MEASURE_S`] of it give the run-out at speed.
pub const RUNUP_HOLD_S: f64 = 3.0;

/// The part of the hold [`runup`] measures the settled run-out over, s.
pub const RUNUP_MEASURE_S: f64 = 1.0;

/// Default run-up rate, rpm/s: slow enough to be quasi-steady through the critical
/// speed (the response's time constant 1/(ζ·ω) ≈ 0.1 s, during which the speed
/// changes by 15 rpm, 1 % of the critical), fast enough for a 26 s run-up.
pub const RUNUP_RPM_PER_S: f64 = 150.0;

/// What a run-up measured.
#[derive(Debug, Clone, PartialEq)]
pub struct RunupResult {
    /// Spin speed at the peak of the run-out during the ramp, rpm.
    pub critical_speed_rpm: f64,
    /// That peak run-out, m.
    pub peak_runout_m: f64,
    /// Largest run-out over the last [`RUNUP_MEASURE_S`] of the hold at the final
    /// speed, m.
    pub max_runout_m: f64,
    /// `(spin rpm, run-out m)` over the whole run, decimated to at most
    /// [`MAX_TRACE_POINTS`] by taking the largest run-out of each bin (the
    /// envelope).
    pub trace: Vec<(f64, f64)>,
}

/// Run-up of the machine of `cfg` from rest (0 rpm, the drive's reference ramping
/// at `ramp_rpm_per_s` to `to_rpm`, no impulse), then [`RUNUP_HOLD_S`] at `to_rpm`.
/// The unbalance's synchronous response peaks at the critical speed.
pub fn runup(
    cfg: &MbMotorConfig,
    ramp_rpm_per_s: f64,
    to_rpm: f64,
) -> Result<RunupResult, ModelError> {
    if !(ramp_rpm_per_s > 0.0 && ramp_rpm_per_s.is_finite() && to_rpm.is_finite()) {
        return Err(ModelError::InvalidConfig(
            "run-up: the ramp rate must be > 0 and the final speed finite",
        ));
    }
    let mut c = *cfg;
    c.initial.spin_rpm = 0.0;
    c.drive.start_rpm = 0.0;
    c.drive.speed_rpm = to_rpm;
    c.drive.ramp_rpm_per_s = ramp_rpm_per_s;
    c.impulse.enabled = false;
    let mut m = MbMotor::new(&c, EXPERIMENT_SEED)?;
    let dt = c.period_s();
    let ramp_s = to_rpm.abs() / ramp_rpm_per_s;
    let ramp_ticks = (ramp_s / dt).ceil() as u64;
    let ticks = ((ramp_s + RUNUP_HOLD_S) / dt).ceil() as u64;
    let measure_from = ticks.saturating_sub((RUNUP_MEASURE_S / dt).ceil() as u64);
    let mut raw = Vec::with_capacity(ticks as usize);
    let (mut crit, mut peak, mut at_speed) = (f64::NAN, 0.0f64, 0.0f64);
    for k in 0..ticks {
        m.apply_safe_state();
        m.advance();
        let r = m.runout_m();
        let rpm = rad_s_to_rpm(m.spin_rate());
        raw.push((rpm, r));
        if k < ramp_ticks && r > peak {
            peak = r;
            crit = rpm;
        }
        if k >= measure_from {
            at_speed = at_speed.max(r);
        }
    }
    Ok(RunupResult {
        critical_speed_rpm: crit,
        peak_runout_m: peak,
        max_runout_m: at_speed,
        trace: envelope(raw),
    })
}

/// [`runup`] to the rated 3840 rpm at [`RUNUP_RPM_PER_S`].
pub fn rated_runup(cfg: &MbMotorConfig) -> Result<RunupResult, ModelError> {
    runup(cfg, RUNUP_RPM_PER_S, RATED_RPM)
}

/// Every n-th point, so that at most [`MAX_TRACE_POINTS`] remain.
fn decimate(v: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    if v.len() <= MAX_TRACE_POINTS {
        return v;
    }
    let step = v.len().div_ceil(MAX_TRACE_POINTS);
    v.into_iter().step_by(step).collect()
}

/// The point of largest second value in each of at most [`MAX_TRACE_POINTS`] bins.
fn envelope(v: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    if v.len() <= MAX_TRACE_POINTS {
        return v;
    }
    let step = v.len().div_ceil(MAX_TRACE_POINTS);
    v.chunks(step)
        .filter_map(|c| {
            c.iter()
                .copied()
                .reduce(|a, b| if b.1 > a.1 { b } else { a })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_decrement_recovers_a_damped_sine() {
        for (f, zeta) in [(22.0, 0.0655), (22.0, 0.1401), (7.3, 0.02), (150.0, 0.16)] {
            let dt = 1e-4;
            let wn = std::f64::consts::TAU * f;
            let wd = wn * (1.0f64 - zeta * zeta).sqrt();
            let x: Vec<f64> = (0..20_000)
                .map(|k| {
                    let t = k as f64 * dt;
                    // An offset decaying slowly, as the pivot's creep leaves it.
                    4e-5 * (-zeta * wn * t).exp() * (wd * t).sin() + 1e-7 * (-t).exp()
                })
                .collect();
            let Some((fm, zm)) = log_decrement(&x, dt) else {
                unreachable!("a decaying sine has peaks")
            };
            eprintln!("f {f} → {fm}, ζ {zeta} → {zm}");
            assert!((fm - f).abs() < 0.005 * f, "f {fm} vs {f}");
            assert!((zm - zeta).abs() < 0.005 * zeta, "ζ {zm} vs {zeta}");
        }
        // Too heavily damped: the fifth cycle is below the hysteresis.
        let x: Vec<f64> = (0..20_000)
            .map(|k| (-0.3 * 138.0 * k as f64 * 1e-4).exp() * (132.0 * k as f64 * 1e-4).sin())
            .collect();
        assert_eq!(log_decrement(&x, 1e-4), None);
        assert_eq!(
            log_decrement(&[0.0, 1.0, 0.0, -1.0, 0.0, 1.0, 0.0], 1e-3),
            None
        );
        assert_eq!(log_decrement(&[], 1e-3), None);
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
    }

    /// The seed's impulse method on the standing rotor: 22 Hz and ζ = 0.0655 at the
    /// documented impulse, a realistic first peak.
    #[test]
    fn passive_impulse_response_matches_the_seed() {
        let cfg = MbMotorConfig::default();
        let r = impulse_test(&cfg, None).unwrap();
        eprintln!(
            "passive: f = {:.3} Hz, ζ = {:.4}, first peak {:.2} µm ({} trace points)",
            r.natural_frequency_hz,
            r.damping_ratio,
            r.first_peak_m * 1e6,
            r.trace.len()
        );
        assert!(
            rel(r.natural_frequency_hz, 22.0) < 0.10,
            "{}",
            r.natural_frequency_hz
        );
        assert!(rel(r.damping_ratio, 0.0655) < 0.03, "{}", r.damping_ratio);
        assert!(
            r.first_peak_m > 1e-5 && r.first_peak_m < 0.75 * 7.5e-5,
            "{}",
            r.first_peak_m
        );
        assert!(r.trace.len() <= MAX_TRACE_POINTS);
        // Reproducible.
        assert_eq!(impulse_test(&cfg, None).unwrap(), r);
    }

    #[test]
    fn magnetic_damper_gives_the_seeds_damping_ratio() {
        let mut cfg = MbMotorConfig::default();
        cfg.damper.enabled = true;
        let r = impulse_test(&cfg, None).unwrap();
        eprintln!(
            "magnetic damper: f = {:.3} Hz, ζ = {:.4}, first peak {:.2} µm",
            r.natural_frequency_hz,
            r.damping_ratio,
            r.first_peak_m * 1e6
        );
        assert!(
            rel(r.natural_frequency_hz, 22.0) < 0.10,
            "{}",
            r.natural_frequency_hz
        );
        assert!(rel(r.damping_ratio, 0.1401) < 0.03, "{}", r.damping_ratio);
    }

    /// The measured damping hardly depends on the impulse: after the first quarter
    /// cycle the pivot sticks (the regularised friction creeps viscously) and the
    /// rotor rocks about it; only at hundreds of µm does the Coulomb slip show.
    #[test]
    fn damping_versus_impulse() {
        let cfg = MbMotorConfig::default();
        let j = [3e-5, 1e-4, 3e-4, 1e-3, 2e-3];
        let pts = damping_vs_impulse(&cfg, &j).unwrap();
        for p in &pts {
            eprintln!(
                "J = {:.0e} N·s: first peak {:7.2} µm, f = {:.3} Hz, ζ = {:.4}",
                p.impulse_n_s,
                p.first_peak_m * 1e6,
                p.natural_frequency_hz,
                p.damping_ratio
            );
        }
        assert_eq!(pts.len(), j.len());
        assert!(
            pts.windows(2)
                .all(|w| w[1].first_peak_m > w[0].first_peak_m)
        );
        let documented = impulse_test(&cfg, None).unwrap();
        assert_eq!(pts[2].damping_ratio, documented.damping_ratio);
        assert!(pts.iter().all(|p| rel(p.damping_ratio, 0.0655) < 0.10));
    }

    /// Rated run-up: the unbalance response peaks at a critical speed bracketed by
    /// the sliding-pivot cylindrical mode and the pinned-pivot forward whirl, and the
    /// run-out at 3840 rpm is within the seed's 75 µm.
    #[test]
    fn runup_through_the_critical_speed() {
        let cfg = MbMotorConfig::default();
        let r = rated_runup(&cfg).unwrap();
        let m = cfg.rotor.mass_kg;
        let k = 2.0 * cfg.bearings.radial_stiffness_n_m;
        let cylindrical = rad_s_to_rpm((k / m).sqrt());
        // Rocking about a pinned pivot: stiffness Σk·(l3 + a)² less the toppling
        // moment of the axial load (m·g + Fa)·l3, inertia Ix + m·l3²; the forward
        // whirl meets the spin where Ω² = K/(I_P − Iz).
        let l3 = cfg.pivot.offset_m;
        let b = &cfg.bearings;
        let kb = b.radial_stiffness_n_m;
        let load = m * cfg.gravity_m_s2 + b.axial_preload_n;
        let kp =
            kb * ((l3 + b.upper_offset_m).powi(2) + (l3 - b.lower_offset_m).powi(2)) - load * l3;
        let ip = cfg.rotor.transverse_inertia_kg_m2 + m * l3 * l3;
        let pinned = rad_s_to_rpm((kp / (ip - cfg.rotor.polar_inertia_kg_m2)).sqrt());
        eprintln!(
            "run-up at {RUNUP_RPM_PER_S} rpm/s: critical {:.0} rpm (cylindrical {cylindrical:.0}, pinned-pivot forward whirl {pinned:.0}, seed 1305), peak run-out {:.1} µm, at 3840 rpm {:.1} µm ({} trace points)",
            r.critical_speed_rpm,
            r.peak_runout_m * 1e6,
            r.max_runout_m * 1e6,
            r.trace.len()
        );
        assert!(
            r.critical_speed_rpm > cylindrical && r.critical_speed_rpm < pinned,
            "{}",
            r.critical_speed_rpm
        );
        assert!(r.max_runout_m < 7.5e-5 && r.max_runout_m > 0.0);
        assert!(r.peak_runout_m < cfg.bearings.clearance_m);
        assert!(r.peak_runout_m > r.max_runout_m);
        assert!(r.trace.len() <= MAX_TRACE_POINTS);
    }

    /// With a frictionless pivot, the critical speed is the cylindrical mode
    /// √(2k/m) (the brief's 1410 rpm estimate).
    #[test]
    fn frictionless_runup_peaks_at_the_cylindrical_mode() {
        let mut cfg = MbMotorConfig::default();
        cfg.pivot.friction = 0.0;
        let r = runup(&cfg, 300.0, 2500.0).unwrap();
        let cylindrical =
            rad_s_to_rpm((2.0 * cfg.bearings.radial_stiffness_n_m / cfg.rotor.mass_kg).sqrt());
        eprintln!(
            "frictionless run-up: critical {:.0} rpm vs cylindrical {cylindrical:.0}, peak {:.1} µm",
            r.critical_speed_rpm,
            r.peak_runout_m * 1e6
        );
        assert!(rel(r.critical_speed_rpm, cylindrical) < 0.15);
    }

    #[test]
    fn runup_rejects_a_zero_ramp() {
        let cfg = MbMotorConfig::default();
        assert!(runup(&cfg, 0.0, 3840.0).is_err());
    }
}
