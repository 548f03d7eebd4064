//! `compare`: the LQR example next to the built-in PID, in process.
//!
//! ```text
//! cargo run --release -p maglev-example-lqr --bin compare [-- --json] [-- --seed N]
//! ```
//!
//! Runs the scenarios step-position, step-orientation and dynamic-environment
//! (`deploy/scenarios/*.toml`) once with the thesis PID and once with the LQR, same
//! seed and same plant, through `maglev_sim::closed_loop::run_closed_loop_with` (the in-process
//! loop that lockstep mode reproduces across processes), and prints a markdown table
//! of the metrics side by side, then the LQR design. `--json` prints JSON instead.

use anyhow::{Context, Result, bail};
use maglev_controller::{Controller, PidController};
use maglev_example_lqr::{LqrConfig, LqrController, LqrDesign, Pole};
use maglev_sim::closed_loop::{RunOutcome, run_closed_loop_with};
use maglev_sim::metrics::{AnalysisMetrics, ScenarioMetrics, StepMetrics, scenario_metrics};
use maglev_sim::scenario::Scenario;
use maglev_types::{ActuatorCommand, SensorFrame};
use serde_json::json;

/// The scenarios compared, in order.
const SCENARIOS: [&str; 3] = ["step-position", "step-orientation", "dynamic-environment"];

struct Args {
    json: bool,
    seed: Option<u64>,
    lqr: LqrConfig,
    lqr_from_file: bool,
    scenarios: Vec<String>,
    delay_ticks: usize,
}

fn parse_args() -> Result<Args> {
    let mut a = Args {
        json: false,
        seed: None,
        lqr: LqrConfig::default(),
        lqr_from_file: false,
        scenarios: Vec::new(),
        delay_ticks: 0,
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        match arg.as_str() {
            "--json" => a.json = true,
            "--seed" => {
                let v = it.next().context("--seed needs a value")?;
                a.seed = Some(v.parse().with_context(|| format!("--seed {v}"))?);
            }
            "--scenario" => {
                a.scenarios
                    .push(it.next().context("--scenario needs a name or a path")?);
            }
            "--delay-ticks" => {
                let v = it.next().context("--delay-ticks needs a value")?;
                a.delay_ticks = v.parse().with_context(|| format!("--delay-ticks {v}"))?;
            }
            "--lqr" => {
                let p = it.next().context("--lqr needs a file")?;
                let text = std::fs::read_to_string(&p).with_context(|| format!("reading {p}"))?;
                let t: toml::Table =
                    toml::from_str(&text).with_context(|| format!("parsing {p}"))?;
                a.lqr = LqrConfig::from_table(&t).with_context(|| format!("[lqr] of {p}"))?;
                a.lqr_from_file = true;
            }
            "-h" | "--help" => {
                println!(
                    "compare: the LQR example and the built-in PID on step-position, \
                     step-orientation and dynamic-environment (in process, same seed)\n\n\
                     usage: compare [--json] [--seed N] [--lqr FILE] [--scenario NAME]... [--delay-ticks N]\n\n  \
                     --json        print JSON instead of the markdown table\n  \
                     --seed N      seed of every random source (default: each scenario's own)\n  \
                     --lqr FILE    take the [lqr] table of FILE (default: the built-in \
                     defaults, designed at each scenario's rotor speed)\n  \
                     --scenario S  compare on scenario S instead (name or path; repeatable; \
                     default step-position, step-orientation, dynamic-environment)\n  \
                     --delay-ticks N  apply every command N control periods late (a \
                     robustness test; default 0, as in lockstep)"
                );
                std::process::exit(0);
            }
            other => bail!("unknown argument `{other}` (try --help)"),
        }
    }
    Ok(a)
}

/// A controller whose commands reach the plant `n` control periods late (the plant
/// holds zero currents until the first one arrives).
struct Delayed {
    inner: Box<dyn Controller>,
    ring: Vec<ActuatorCommand>,
    next: usize,
}

impl Delayed {
    fn new(inner: Box<dyn Controller>, n: usize) -> Self {
        Delayed {
            inner,
            ring: vec![ActuatorCommand::default(); n + 1],
            next: 0,
        }
    }
}

impl Controller for Delayed {
    fn step(&mut self, frame: &SensorFrame) -> ActuatorCommand {
        let len = self.ring.len();
        self.ring[self.next] = self.inner.step(frame);
        self.next = (self.next + 1) % len;
        // The oldest entry: the command of n frames ago.
        self.ring[self.next]
    }

    fn reset(&mut self) {
        self.inner.reset();
        self.ring.fill(ActuatorCommand::default());
        self.next = 0;
    }

    fn internals(&self) -> Option<&maglev_controller::ControllerInternals> {
        self.inner.internals()
    }
}

/// The metrics of one controller on one scenario.
/// One controller's metrics on one scenario (`--json`).
#[derive(serde::Serialize)]
struct Measured {
    /// `pid` or `lqr`.
    controller: String,
    /// Mean Σ ΔI² over every tick of every run, A².
    mean_loss_a2: f64,
    /// The scenario's metrics.
    #[serde(flatten)]
    metrics: ScenarioMetrics,
}

fn measure(
    s: &Scenario,
    seed: u64,
    which: &str,
    args: &Args,
) -> Result<(Measured, Vec<RunOutcome>)> {
    let mut runs = Vec::new();
    for spec in &s.runs {
        let ticks = (spec.duration_s * spec.plant.control_rate_hz).round() as u64;
        let mut controller: Box<dyn Controller> = match which {
            "pid" => Box::new(PidController::new(&spec.controller).context("building the PID")?),
            _ => {
                // The compare binary sees the plant: unless a file says otherwise,
                // design at the scenario's speed.
                let lqr = if args.lqr_from_file {
                    args.lqr
                } else {
                    LqrConfig {
                        rotor_speed_rpm: spec.plant.drive.speed_rpm,
                        ..args.lqr
                    }
                };
                Box::new(LqrController::new(&spec.controller, &lqr).context("designing the LQR")?)
            }
        };
        if args.delay_ticks > 0 {
            controller = Box::new(Delayed::new(controller, args.delay_ticks));
        }
        let r = run_closed_loop_with(&spec.name, &spec.plant, controller.as_mut(), seed, ticks, 0)
            .with_context(|| format!("{} with the {which}", s.name))?;
        runs.push(r);
    }
    let metrics = scenario_metrics(s, seed, &runs);
    let loss: Vec<f64> = runs.iter().flat_map(|r| r.loss.iter().copied()).collect();
    let mean = loss.iter().sum::<f64>() / loss.len().max(1) as f64;
    let m = Measured {
        controller: which.to_string(),
        mean_loss_a2: mean,
        metrics,
    };
    Ok((m, runs))
}

fn fmt_opt(v: Option<f64>, scale: f64, digits: usize) -> String {
    match v {
        Some(x) => format!("{:.*}", digits, x * scale),
        None => "n/a".to_string(),
    }
}

fn row(scenario: &str, who: &str, m: &Measured) -> String {
    let step = match &m.metrics.analysis {
        Some(AnalysisMetrics::Step(s)) => Some(s),
        _ => None,
    };
    let dash = |f: fn(&StepMetrics) -> Option<f64>, scale: f64| {
        step.map_or("–".to_string(), |s| fmt_opt(f(s), scale, 1))
    };
    format!(
        "| {scenario} | {who} | {} | {} | {} | {} | {} | {} | {} |",
        dash(|s| Some(s.overshoot_pct), 1.0),
        dash(|s| s.rise_time_s, 1e3),
        dash(|s| s.settling_time_s, 1e3),
        fmt_opt(Some(m.metrics.max_radial_displacement_m), 1e3, 4),
        fmt_opt(Some(m.metrics.max_tilt_rad), 1e3, 4),
        fmt_opt(Some(m.mean_loss_a2), 1.0, 2),
        if m.metrics.within_limits { "yes" } else { "NO" },
    )
}

fn poles_line(p: &[Pole]) -> String {
    p.iter()
        .map(|p| {
            if p.im_rad_s.abs() > 1e-9 {
                format!("{:.1} Hz ζ {:.2}", p.natural_hz, p.damping)
            } else {
                format!("{:.1} Hz (real)", p.natural_hz)
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

fn print_design(d: &LqrDesign) {
    println!();
    println!(
        "LQR design at {:.1} rad/s, period {} µs (Riccati iterations: position {}, tilt {}, observers {} and {}):",
        d.design_speed_rad_s,
        d.period_s * 1e6,
        d.iterations[0],
        d.iterations[1],
        d.iterations[2],
        d.iterations[3]
    );
    let k = d.position_gain;
    println!(
        "- position gain: {:.0} N/m, {:.0} N·s/m, {:.0} N/(m·s)",
        k[0], k[1], k[2]
    );
    let t = d.tilt_gain;
    println!(
        "- tilt gain (τx row): {:.0} / {:.0} N·m/rad, {:.1} / {:.1} N·m·s/rad, {:.0} / {:.0} N·m/(rad·s) (own / cross axis)",
        t[0][0], t[0][1], t[0][2], t[0][3], t[0][4], t[0][5]
    );
    println!("- position poles: {}", poles_line(&d.position_poles));
    println!("- tilt poles: {}", poles_line(&d.tilt_poles));
    println!(
        "- observer poles: position {}; tilt {}",
        poles_line(&d.position_observer_poles),
        poles_line(&d.tilt_observer_poles)
    );
}

fn main() -> Result<()> {
    let args = parse_args()?;
    let mut table = Vec::new();
    let mut docs = Vec::new();
    let names: Vec<String> = if args.scenarios.is_empty() {
        SCENARIOS.iter().map(|s| s.to_string()).collect()
    } else {
        args.scenarios.clone()
    };
    for name in &names {
        let name = name.as_str();
        let s = Scenario::resolve(name).with_context(|| format!("loading scenario {name}"))?;
        let seed = args.seed.unwrap_or(s.seed);
        let (pid, _) = measure(&s, seed, "pid", &args)?;
        let (lqr, _) = measure(&s, seed, "lqr", &args)?;
        table.push(row(name, "PID", &pid));
        table.push(row(name, "LQR", &lqr));
        docs.push(json!({"scenario": name, "seed": seed, "pid": pid, "lqr": lqr}));
    }
    let design_ctl = LqrController::new(&maglev_controller::ControllerConfig::default(), &args.lqr)
        .context("designing the LQR")?;
    let design = design_ctl.design();
    if args.json {
        let out = json!({"scenarios": docs, "lqr_design": design});
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!(
        "| scenario | controller | overshoot % | rise time ms | settling time ms | max radial displacement mm | max tilt mrad | mean loss Σ ΔI² A² | within limits |"
    );
    println!("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |");
    for r in table {
        println!("{r}");
    }
    print_design(design);
    Ok(())
}
