//! The `maglev` command line: argument types (clap) and the `run` entry point that
//! `main` calls, so tests can drive the CLI without a subprocess.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use maglev_plant::config::MachineGeometry;
use maglev_plant::{Coefficients, MachineCoefficients};
use serde_json::{Value, json};

use maglev_report::output::write_outputs;
use maglev_sim::closed_loop::run_closed_loop;
use maglev_sim::metrics::scenario_metrics;
use maglev_sim::scenario::{Scenario, builtin_names, scenario_dir};

/// maglev-rt: a real-time control testbed for the self-bearing cone-shaped
/// Lorentz-type flywheel machine.
#[derive(Debug, Parser)]
#[command(name = "maglev", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Inspect the machine model.
    #[command(subcommand)]
    Model(ModelCommand),
    /// Run a scenario's closed loop in one process, faster than real time and
    /// bit-exact for a seed.
    Simulate(SimulateArgs),
    /// List the built-in scenarios.
    Scenarios,
    /// Run the plant, the controller and the logger as separate processes over
    /// iceoryx2, pinned and timed, and write DIR/report.json. With no arguments: the
    /// dynamic-environment scenario for 5 s in realtime mode (deploy/default.toml).
    #[command(
        after_help = "Exit status: 0 every service exited cleanly and the rotor stayed within its limits; \
1 the run completed but the rotor went beyond a limit (NOT STABLE); \
2 a service failed (did not start, could not connect, crashed or exited with an error), or the run could not be set up; \
3 faults occurred and were recovered: the controller failed, was restarted ([run] controller_restart = \"on-failure\") and the rotor re-levitated after every failure, and every service exited cleanly at the end."
    )]
    Run(RunArgs),
    /// Regenerate report.json, report.md and the figures of a run folder from its
    /// run.mcap and HdrHistogram logs (a run without run.mcap, --no-logger: report.md
    /// and latency figures from its report.json and HdrHistogram logs).
    Report {
        /// The run folder (written by `maglev run`).
        dir: PathBuf,
        /// Print report.json instead of the summary.
        #[arg(long)]
        json: bool,
        /// Replace a report built from the complete recording by one of a truncated
        /// run.mcap (without it, a truncated file never overwrites a better report).
        #[arg(long)]
        force: bool,
    },
    /// Replay a recording's sensor frames through a controller (the built-in in
    /// this process by default, or a controller process), in the order the
    /// recorded controller answered them, and compare every command bit for bit
    /// with the recorded one (host timestamps excluded).
    #[command(
        after_help = "The recording is replayed in segments, one per controller process (a restart by the launcher starts a fresh controller); a frame the recording lacks ends its segment, and the commands after it are counted as not checked.\n\nExit status: 0 every recorded command reproduced bit-exact; 1 a command diverged (or the recording has no command); 3 none diverged but the recording lacks frames the controller answered, so some commands were not checked; 2 the folder could not be read."
    )]
    Replay {
        /// The run folder (written by `maglev run`).
        dir: PathBuf,
        /// Replay through this controller program instead of the built-in PID in
        /// this process: it is started as for `maglev run --controller-cmd`, in
        /// lockstep, in a namespace of the replay's own, once per segment.
        #[arg(long, value_name = "CMD", conflicts_with = "process")]
        controller_cmd: Option<String>,
        /// Replay through the built-in controller as a process (`maglev controller`,
        /// over iceoryx2 in lockstep) instead of in this process.
        #[arg(long)]
        process: bool,
        /// Print the outcome as JSON.
        #[arg(long)]
        json: bool,
    },
    /// A long run watched live and judged at the end: determinism, resources and
    /// timing verdicts, one row of figures per minute, optional chaos faults.
    #[command(
        after_help = "The duration is wall time. Results land in the run folder beside the run's own files: soak.md, soak.json, soak-timeline.png.\n\nVerdicts that do not apply (timing in lockstep, which has no deadlines, or under --chaos, whose faults cause misses by design) are shown as N/A and do not count.\n\nExit status: 0 every verdict that applies passed; 1 a verdict failed; 3 none failed but one could not be checked (say, resources when fewer than two rows follow the warm-up); 2 the run failed."
    )]
    Soak(maglev_harness::soak::SoakArgs),
    /// Inspect iceoryx2 resources.
    #[command(subcommand)]
    Ipc(IpcCommand),
    /// The wire contract: its field tables and the files generated from them.
    #[command(subcommand)]
    Contract(ContractCommand),
    /// Run the plant integrator service alone (`maglev run` starts it for you).
    Plant(maglev_plant::service::PlantOptions),
    /// Run the built-in 10 kHz controller service alone (`maglev run` starts it).
    Controller(maglev_controller::service::ControllerOptions),
    /// Run the logging service alone (`maglev run` starts it).
    Logger(maglev_logger::LoggerOptions),
    /// Forward chosen streams of a namespace between iceoryx2 and Zenoh (TCP), both
    /// ways, as the run config's `[bridge]` says (streams, directions, decimation,
    /// peer or client, endpoints); counts what it forwards and drops.
    Bridge(maglev_bridge::BridgeOptions),
}

impl Command {
    /// Whether this subcommand is one of the services (they log at `info` by
    /// default, the user-facing commands at `warn`).
    pub fn is_service(&self) -> bool {
        matches!(
            self,
            Command::Plant(_) | Command::Controller(_) | Command::Logger(_) | Command::Bridge(_)
        )
    }
}

/// `maglev ipc …`
#[derive(Debug, Subcommand)]
pub enum IpcCommand {
    /// List the maglev iceoryx2 services that exist on this host (optionally of one
    /// namespace); exit code 1 if there are any.
    List {
        /// Only services of this namespace.
        #[arg(long)]
        namespace: Option<String>,
    },
}

/// `maglev contract …`
#[derive(Debug, Subcommand)]
pub enum ContractCommand {
    /// Print the field tables as JSON: every payload with its iceoryx2 type name,
    /// size, alignment and fields (name, type, length, offset, unit, meaning).
    Show,
    /// Regenerate the files made from the field tables under ROOT (default: the
    /// repository containing the working directory): the Python mirrors
    /// (sdk/python/maglev_sdk/contract.py), the C header (sdk/c/maglev_contract.h)
    /// and docs/contract.md.
    Write {
        /// Repository root.
        #[arg(long, value_name = "DIR")]
        root: Option<PathBuf>,
    },
    /// Print one generated file: python, c or markdown.
    Print {
        /// Which file.
        #[arg(value_parser = ["python", "c", "markdown"])]
        what: String,
    },
}

/// `maglev run …`
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Run configuration (TOML: scenario, duration_s, [run], [plant], [controller],
    /// [rt.plant|controller|logger]). Default: deploy/default.toml if found, else
    /// built-in defaults.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Simulated length of the run: seconds, or a number with a unit (250ms, 20s,
    /// 5min, 1h); at most 10 days.
    #[arg(long, value_name = "DURATION", conflicts_with = "ticks", value_parser = maglev_runtime::config::parse_duration_s)]
    pub duration: Option<f64>,
    /// Length of the run in control ticks (100 µs each at 10 kHz).
    #[arg(long)]
    pub ticks: Option<u64>,
    /// realtime: the plant is the clock master, 10 kHz on absolute deadlines.
    /// lockstep: the plant waits for each command; bit-exact, as fast as possible.
    #[arg(long, value_parser = ["realtime", "lockstep"])]
    pub mode: Option<String>,
    /// Output folder (default: runs/<unix-time>-<mode>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Seed of every random source.
    #[arg(long)]
    pub seed: Option<u64>,
    /// iceoryx2 namespace (default: unique per run).
    #[arg(long, value_name = "NS")]
    pub namespace: Option<String>,
    /// Replace the built-in controller by this shell command (see
    /// docs/controllers.md). It starts on the [rt.controller] core and scheduling of
    /// the mode, with MAGLEV_CONFIG, MAGLEV_NAMESPACE, MAGLEV_MODE, MAGLEV_STATS,
    /// MAGLEV_HIST_DIR, MAGLEV_MACHINE and MAGLEV_NONCE in its environment; it must
    /// announce itself on maglev/<NS>/handshake with that nonce, then answer each
    /// SensorFrame on maglev/<NS>/sensor with an ActuatorCommand on
    /// maglev/<NS>/command.
    #[arg(long, value_name = "CMD")]
    pub controller_cmd: Option<String>,
    /// Make any refused real-time request (affinity, SCHED_FIFO, mlockall) fatal.
    #[arg(long)]
    pub require_rt: bool,
    /// Grace period between SIGINT and SIGKILL when stopping the services, ms.
    #[arg(long, default_value_t = 3000)]
    pub grace_ms: u64,
    /// Print report.json instead of the human summary.
    #[arg(long)]
    pub json: bool,
    /// Run without the logger (no recording): to measure the logger's effect on the
    /// plant's timing.
    #[arg(long)]
    pub no_logger: bool,
    /// Run the controller as on another host: in its own iceoryx2 domain
    /// (MAGLEV_IOX_DOMAIN=z<pid>), its streams carried by two `maglev bridge`
    /// processes over Zenoh TCP on localhost. The bridges' configs
    /// (bridge-plant.toml, bridge-remote.toml) and the controller's own files
    /// (remote/) land in the run folder; the report takes the controller's row from
    /// its bridged statistics and events.
    #[arg(long)]
    pub via_zenoh: bool,
    /// Serve a live view of the run for Foxglove (WebSocket, JSON channels with
    /// schemas: /maglev/truth, /maglev/command, /maglev/latency, /maglev/stats) on
    /// ADDR (default 127.0.0.1:8765), decimated to --live-rate-hz; in Foxglove:
    /// "Open connection", ws://ADDR. Served by a `maglev bridge` process
    /// (bridge-live.toml in the run folder; with --via-zenoh, by the plant side's).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub live: Option<String>,
    /// Messages per second per live-view channel, 1 to 1000.
    #[arg(long, value_name = "HZ", default_value_t = 100.0, requires = "live")]
    pub live_rate_hz: f64,
}

/// `maglev model …`
#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// The machine as a controller sees it: the pose formulas of the sensors, the
    /// allocation matrix (wrench [Fx, Fy, τx, τy] to the six currents), the axial
    /// gain (N per A of ΔI_P), the thermal current limit and the rotor's mass
    /// properties, from the [controller] nominal model of a run config (what a
    /// controller in another language needs; `maglev run` writes the same JSON to
    /// DIR/machine.json and passes its path in MAGLEV_MACHINE).
    Allocation {
        /// Print JSON (the default is a short table).
        #[arg(long)]
        json: bool,
        /// Run config whose [controller] table to use (default: deploy/default.toml
        /// if found, else the built-in defaults).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
    },
    /// Print the strand and phase force/torque coefficients derived from the geometry
    /// (thesis Tables 5-8), in N·A⁻¹·T⁻¹ and N·m·A⁻¹·T⁻¹.
    Coefficients {
        /// Print JSON: {"strand":{"upper":[6],"lower":[6]},"phase":{"upper":{"A":[6],…},…}}
        /// with each array ordered K_Fx, K_Fy, K_Fz, K_τx, K_τy, K_τz.
        #[arg(long)]
        json: bool,
    },
}

/// `maglev simulate …`
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Built-in scenario name (see `maglev scenarios`) or path to a scenario TOML file.
    #[arg(long, short)]
    pub scenario: String,
    /// Seed of every random source (noise, disturbances, mismatch); default: the
    /// scenario's own.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print the metrics as JSON on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Write metrics.json, a CSV time series per run and PNG figures into DIR.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Record every Nth tick in the CSV/plots (default: every tick up to 50 000
    /// samples per run, decimated beyond). Metrics always use every tick.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub trace_every: u64,
    /// Override the simulated duration of every run: seconds, or a number with a
    /// unit (250ms, 20s, 5min, 1h); at most 10 days.
    #[arg(long, value_name = "DURATION", value_parser = maglev_runtime::config::parse_duration_s)]
    pub duration: Option<f64>,
}

/// Runs the CLI; returns the process exit code.
pub fn run(cli: Cli, out: &mut dyn Write) -> Result<u8> {
    match cli.command {
        Command::Model(ModelCommand::Coefficients { json }) => coefficients(json, out),
        Command::Model(ModelCommand::Allocation { json, config }) => allocation(json, config, out),
        Command::Simulate(args) => simulate(&args, out),
        Command::Run(args) => run_services(&args, out),
        Command::Ipc(IpcCommand::List { namespace }) => ipc_list(namespace.as_deref(), out),
        Command::Contract(c) => contract(c, out),
        Command::Plant(opts) => {
            if let Some(c) = &opts.config {
                maglev_plant::service::require_file(c)?;
            }
            let s = maglev_plant::service::run(&opts)?;
            eprintln!(
                "maglev plant: {} ticks, {} deadline misses, jitter p99 {} ns",
                s.ticks, s.deadline_misses, s.period_jitter_ns.p99
            );
            Ok(0)
        }
        Command::Controller(opts) => {
            let s = maglev_controller::service::run_builtin(&opts)?;
            eprintln!(
                "maglev controller: {} frames, {} late, exec p99 {} ns",
                s.ticks, s.deadline_misses, s.exec_ns.p99
            );
            Ok(0)
        }
        Command::Logger(opts) => {
            maglev_logger::run(&opts)?;
            Ok(0)
        }
        Command::Bridge(opts) if opts.check => {
            writeln!(out, "{}", maglev_bridge::check(&opts)?)?;
            Ok(0)
        }
        Command::Bridge(opts) => {
            for (route, c) in maglev_bridge::run(&opts)? {
                eprintln!(
                    "maglev bridge: {route}: {} forwarded, {} decimated, {} of another type, {} undecodable, {} not from the bound controller, {} send failures",
                    c.forwarded,
                    c.decimated,
                    c.wrong_type,
                    c.undecodable,
                    c.foreign,
                    c.send_failures
                );
            }
            Ok(0)
        }
        Command::Soak(a) => maglev_harness::soak::soak(&a, out),
        Command::Replay {
            dir,
            controller_cmd,
            process,
            json,
        } => {
            let o = if controller_cmd.is_some() || process {
                maglev_harness::replay_process::replay_process(&dir, controller_cmd.as_deref())?
            } else {
                maglev_harness::replay::replay_builtin(&dir)?
            };
            if json {
                writeln!(out, "{}", serde_json::to_string_pretty(&o)?)?;
            } else {
                writeln!(out, "{}", o.describe())?;
            }
            Ok(o.exit_code())
        }
        Command::Report { dir, json, force } => {
            let r = maglev_report::files::write_all(&dir, force)?;
            if json {
                writeln!(out, "{}", serde_json::to_string_pretty(&r)?)?;
            } else {
                r.print_summary(&dir, out)?;
                writeln!(
                    out,
                    "wrote report.json, report.md and figures to {}",
                    dir.display()
                )?;
            }
            Ok(0)
        }
        Command::Scenarios => {
            let names = builtin_names();
            if names.is_empty() {
                bail!("no scenarios found in {}", scenario_dir().display());
            }
            for n in names {
                let path = maglev_sim::scenario::scenario_path(&n)?;
                let machine = maglev_sim::scenario::scenario_machine(&path)?;
                let description = match machine {
                    maglev_types::MachineKind::MbMotor => {
                        maglev_sim::scenario::mb::MbScenario::load(&path)?.description
                    }
                    maglev_types::MachineKind::Cone => Scenario::load(&path)?.description,
                };
                writeln!(out, "{n:<22} {:<9} {description}", machine.name())?;
            }
            Ok(0)
        }
    }
}

fn contract(c: ContractCommand, out: &mut dyn Write) -> Result<u8> {
    use maglev_types::generate;
    match c {
        ContractCommand::Show => {
            let payloads: Vec<Value> = maglev_types::PAYLOADS
                .iter()
                .map(|p| {
                    let fields: Vec<Value> = p
                        .fields
                        .iter()
                        .map(|f| {
                            json!({"name": f.name, "type": f.kind.rust(), "len": f.len,
                                   "array": f.array, "offset": f.offset, "size": f.size(),
                                   "unit": f.unit, "doc": f.doc_line()})
                        })
                        .collect();
                    json!({"name": p.name, "type_name": p.type_name, "size": p.size,
                           "align": p.align, "doc": p.doc_line(), "fields": fields})
                })
                .collect();
            let streams: Vec<Value> = maglev_types::Stream::ALL
                .iter()
                .map(|s| {
                    json!({"stream": s.suffix(), "payload": s.payload_for(&<maglev_types::Cone as maglev_types::Machine>::DESC).name,
                           "payload_by_machine": maglev_types::MachineKind::ALL.iter()
                               .map(|m| (m.name().to_string(), json!(s.payload_for(m.desc()).name)))
                               .collect::<serde_json::Map<_, _>>(),
                           "history": s.history(), "max_publishers": s.max_publishers()})
                })
                .collect();
            writeln!(
                out,
                "{}",
                serde_json::to_string_pretty(&json!({
                    "contract_version": maglev_types::CONTRACT_VERSION,
                    "payloads": payloads,
                    "streams": streams,
                }))?
            )?;
        }
        ContractCommand::Write { root } => {
            let root = match root {
                Some(r) => r,
                None => maglev_sim::run::default_config_path()
                    .and_then(|p| p.parent().and_then(|d| d.parent()).map(PathBuf::from))
                    .context("no repository found above the working directory (it has deploy/default.toml); pass --root")?,
            };
            for (rel, text) in generate::files() {
                let path = root.join(rel);
                if let Some(d) = path.parent() {
                    std::fs::create_dir_all(d)
                        .with_context(|| format!("creating {}", d.display()))?;
                }
                std::fs::write(&path, text)
                    .with_context(|| format!("writing {}", path.display()))?;
                writeln!(out, "wrote {}", path.display())?;
            }
        }
        ContractCommand::Print { what } => {
            let text = match what.as_str() {
                "python" => generate::python(),
                "c" => generate::c_header(),
                _ => generate::markdown(),
            };
            write!(out, "{text}")?;
        }
    }
    Ok(0)
}

fn allocation(as_json: bool, config: Option<PathBuf>, out: &mut dyn Write) -> Result<u8> {
    let resolved = maglev_sim::run::resolve(&maglev_sim::run::ConfigRequest {
        file: config,
        ..maglev_sim::run::ConfigRequest::default()
    })?;
    let c: maglev_controller::ControllerConfig = match resolved.machine {
        maglev_types::MachineKind::Cone => resolved.controller_config()?,
        #[allow(unreachable_patterns)]
        other => anyhow::bail!(
            "`maglev model allocation` is the cone machine's current allocation; the config's machine is {}",
            other.name()
        ),
    };
    let view = maglev_controller::MachineView::new(&c.nominal, c.allocation, c.current_limit_a)
        .context("building the nominal model")?;
    let j = view.to_json();
    if as_json {
        writeln!(out, "{}", serde_json::to_string_pretty(&j)?)?;
        return Ok(0);
    }
    writeln!(
        out,
        "allocation ({}): lateral currents [A] = M · [Fx N, Fy N, τx N·m, τy N·m]",
        j["allocation"]["method"].as_str().unwrap_or("?")
    )?;
    let names = maglev_types::CURRENT_NAMES;
    if let Some(rows) = j["allocation"]["matrix_a_per_demand"].as_array() {
        for (name, row) in names.iter().zip(rows) {
            let cells: Vec<String> = row
                .as_array()
                .map(|r| {
                    r.iter()
                        .map(|v| format!("{:>12.5e}", v.as_f64().unwrap_or(f64::NAN)))
                        .collect()
                })
                .unwrap_or_default();
            writeln!(out, "  {name:<4} {}", cells.join(" "))?;
        }
    }
    writeln!(
        out,
        "axial: ΔI_P [A] = Fz [N] / {:.5} N/A",
        view.axial_n_per_a()
    )?;
    writeln!(
        out,
        "thermal limit: {:.3} A per current ({})",
        view.current_limit_a(),
        j["limit_rule"].as_str().unwrap_or("")
    )?;
    writeln!(out, "rotor weight m·g: {:.4} N", view.weight_n())?;
    if let Some(p) = j["sensors"]["pose"].as_array() {
        writeln!(out, "pose from the sensors:")?;
        for l in p {
            writeln!(out, "  {}", l.as_str().unwrap_or(""))?;
        }
    }
    Ok(0)
}

fn coefficients_json(c: &MachineCoefficients) -> Value {
    let unit = |u: &maglev_plant::coefficients::UnitCoefficients| json!({"A": u.phase[0].0, "B": u.phase[1].0, "C": u.phase[2].0});
    json!({
        "strand": {"upper": c.upper.strand.0, "lower": c.lower.strand.0},
        "phase": {"upper": unit(&c.upper), "lower": unit(&c.lower)},
    })
}

fn coefficients(as_json: bool, out: &mut dyn Write) -> Result<u8> {
    let c = MachineCoefficients::from_geometry(&MachineGeometry::default())
        .context("deriving the coefficients")?;
    if as_json {
        writeln!(
            out,
            "{}",
            serde_json::to_string_pretty(&coefficients_json(&c))?
        )?;
        return Ok(0);
    }
    let header = format!(
        "{:<10}{:>11}{:>11}{:>11}{:>11}{:>11}{:>11}",
        "", "K_Fx", "K_Fy", "K_Fz", "K_τx", "K_τy", "K_τz"
    );
    let row = |name: &str, k: &Coefficients| {
        let mut s = format!("{name:<10}");
        for v in k.0 {
            s.push_str(&format!("{:>11}", significant(v, 5)));
        }
        s
    };
    writeln!(
        out,
        "Force coefficients in N/(A·T), torque coefficients in N·m/(A·T)\n"
    )?;
    writeln!(
        out,
        "Table 5: one strand, upper unit (β = +40°, hc = 0.6 m)\n{header}"
    )?;
    writeln!(out, "{}", row("strand", &c.upper.strand))?;
    writeln!(out, "\nTable 6: phase totals, upper unit\n{header}")?;
    for (n, k) in ["A", "B", "C"].iter().zip(&c.upper.phase) {
        writeln!(out, "{}", row(n, k))?;
    }
    writeln!(
        out,
        "\nTable 7: one strand, lower unit (β = −40°, hc = 0.7 m)\n{header}"
    )?;
    writeln!(out, "{}", row("strand", &c.lower.strand))?;
    writeln!(out, "\nTable 8: phase totals, lower unit\n{header}")?;
    for (n, k) in ["A", "B", "C"].iter().zip(&c.lower.phase) {
        writeln!(out, "{}", row(n, k))?;
    }
    Ok(0)
}

/// `v` with `digits` significant digits, in plain decimal notation like the thesis.
fn significant(v: f64, digits: i32) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let decimals = (digits - 1 - v.abs().log10().floor() as i32).max(0) as usize;
    format!("{v:.decimals$}")
}

fn simulate(args: &SimulateArgs, out: &mut dyn Write) -> Result<u8> {
    let path = maglev_sim::scenario::scenario_path(&args.scenario)?;
    if maglev_sim::scenario::scenario_machine(&path)? == maglev_types::MachineKind::MbMotor {
        return simulate_mb(args, &path, out);
    }
    let mut scenario = Scenario::resolve(&args.scenario)?;
    if let Some(d) = args.duration {
        maglev_runtime::config::check_duration_s("--duration", d).map_err(anyhow::Error::msg)?;
        scenario.duration_s = d;
        for r in &mut scenario.runs {
            r.duration_s = d;
        }
    }
    let seed = args.seed.unwrap_or(scenario.seed);
    let mut runs = Vec::with_capacity(scenario.runs.len());
    for spec in &scenario.runs {
        let ticks = (spec.duration_s * spec.plant.control_rate_hz).round() as u64;
        let r = run_closed_loop(
            &spec.name,
            &spec.plant,
            &spec.controller,
            seed,
            ticks,
            args.trace_every,
        )
        .with_context(|| format!("run `{}` of scenario {}", spec.name, scenario.name))?;
        runs.push(r);
    }
    let metrics = scenario_metrics(&scenario, seed, &runs);
    if let Some(dir) = &args.out {
        let files = write_outputs(dir, &scenario, seed, &runs, &metrics)?;
        if !args.json {
            writeln!(out, "wrote {} files to {}", files.len(), dir.display())?;
        }
    }
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&metrics)?)?;
    } else {
        print_summary(&metrics, out)?;
    }
    Ok(0)
}

/// `maglev simulate` of an MB motor scenario: its figures, the trace, and for a
/// passive impulse scenario the damping ratio against the impulse.
fn simulate_mb(args: &SimulateArgs, path: &std::path::Path, out: &mut dyn Write) -> Result<u8> {
    use maglev_report::plot::{Line, Panel};
    use maglev_sim::scenario::mb::{MbAnalysis, MbScenario};
    let s = MbScenario::load(path)?;
    if args.trace_every != 0 {
        bail!(
            "--trace-every applies to the cone machine's scenarios; an mb-motor scenario's trace is its response (at most 10 000 points)"
        );
    }
    if let Some(d) = args.duration {
        maglev_runtime::config::check_duration_s("--duration", d).map_err(anyhow::Error::msg)?;
    }
    let seed = args.seed.unwrap_or(s.seed);
    let o = maglev_sim::scenario::mb::run(&s, seed, args.duration)
        .with_context(|| format!("scenario {}", s.name))?;
    let mut metrics = o.metrics.clone();
    metrics["digest"] = serde_json::json!(o.digest);
    let passive_impulse =
        matches!(s.analysis, MbAnalysis::Impulse { controller: false }) && !s.plant.damper.enabled;
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let mut files = Vec::new();
        let (x_label, y_label, csv_head) = match s.analysis {
            MbAnalysis::Impulse { .. } => {
                ("time [s]", "axis X at the upper bearing [m]", "t_s,x_m")
            }
            MbAnalysis::Runup => ("speed [rpm]", "run-out [m]", "speed_rpm,runout_m"),
        };
        let csv = dir.join(format!("{}.csv", s.name));
        let mut text = format!("{csv_head}\n");
        for (a, b) in &o.trace {
            text.push_str(&format!("{a:e},{b:e}\n"));
        }
        std::fs::write(&csv, text).with_context(|| format!("writing {}", csv.display()))?;
        files.push(csv);
        let png = dir.join(format!("{}.png", s.name));
        let limit = match s.analysis {
            MbAnalysis::Runup => Some((s.plant.runout_limit_m, "run-out target".to_string())),
            MbAnalysis::Impulse { .. } => None,
        };
        maglev_report::plot::xy_plot(
            &png,
            &format!("{} — {}", s.name, s.description),
            x_label,
            &[Panel {
                y_label: y_label.into(),
                lines: vec![Line {
                    label: s.name.clone(),
                    points: o.trace.clone(),
                }],
                limit,
                show_limit_range: false,
            }],
        )?;
        files.push(png);
        if passive_impulse {
            // The pivot's Coulomb friction makes the measured damping depend on the
            // amplitude: ζ against the first peak over two decades of impulse.
            let impulses = [3e-5, 1e-4, 3e-4, 1e-3, 2e-3];
            let pts = maglev_plant::mb_motor::analysis::damping_vs_impulse(&s.plant, &impulses)?;
            metrics["damping_vs_impulse"] = serde_json::json!(pts
                .iter()
                .map(|p| serde_json::json!({"impulse_n_s": p.impulse_n_s, "first_peak_m": p.first_peak_m,
                    "natural_frequency_hz": p.natural_frequency_hz, "damping_ratio": p.damping_ratio}))
                .collect::<Vec<_>>());
            let png = dir.join("damping-vs-amplitude.png");
            maglev_report::plot::xy_plot(
                &png,
                "MB motor, passive: damping ratio against the impulse's first peak (seed: 0.0655)",
                "first peak at the upper probe plane [m]",
                &[Panel {
                    y_label: "damping ratio ζ [1]".into(),
                    lines: vec![Line {
                        label: "log decrement, first 4 cycles".into(),
                        points: pts
                            .iter()
                            .map(|p| (p.first_peak_m, p.damping_ratio))
                            .collect(),
                    }],
                    limit: None,
                    show_limit_range: false,
                }],
            )?;
            files.push(png);
        }
        let mj = dir.join("metrics.json");
        std::fs::write(&mj, serde_json::to_string_pretty(&metrics)? + "\n")
            .with_context(|| format!("writing {}", mj.display()))?;
        files.push(mj);
        if !args.json {
            writeln!(out, "wrote {} files to {}", files.len(), dir.display())?;
        }
    }
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&metrics)?)?;
    } else {
        writeln!(out, "scenario {} (mb-motor): {}", s.name, s.description)?;
        if let Some(m) = metrics.as_object() {
            for (k, v) in m {
                if !v.is_array() && !v.is_object() {
                    writeln!(out, "{k:<34} {v}")?;
                }
            }
        }
    }
    Ok(0)
}

fn run_services(a: &RunArgs, out: &mut dyn Write) -> Result<u8> {
    let req = maglev_harness::launcher::RunRequest {
        config: maglev_sim::run::ConfigRequest {
            file: a.config.clone(),
            duration_s: a.duration,
            ticks: a.ticks,
            mode: a.mode.as_deref().map(|m| {
                if m == "lockstep" {
                    maglev_runtime::Mode::Lockstep
                } else {
                    maglev_runtime::Mode::Realtime
                }
            }),
            seed: a.seed,
            namespace: a.namespace.clone(),
            require_rt: a.require_rt,
        },
        out: a.out.clone(),
        controller_cmd: a.controller_cmd.clone(),
        grace_ms: a.grace_ms,
        quiet: a.json,
        no_logger: a.no_logger,
        via_zenoh: a.via_zenoh,
        live: a.live.as_ref().map(|l| maglev_bridge::live::LiveConfig {
            enabled: true,
            listen: l.clone(),
            rate_hz: a.live_rate_hz,
        }),
    };
    let (dir, report) = maglev_harness::launcher::run(&req)?;
    if a.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&report)?)?;
    } else {
        report.print_summary(&dir, out)?;
    }
    report.print_exit_status(&dir, a.no_logger, out)
}

fn ipc_list(namespace: Option<&str>, out: &mut dyn Write) -> Result<u8> {
    let found = maglev_runtime::ipc::list_services(namespace)?;
    for n in &found {
        writeln!(out, "{n}")?;
    }
    Ok(u8::from(!found.is_empty()))
}

fn print_summary(m: &Value, out: &mut dyn Write) -> Result<()> {
    let Some(obj) = m.as_object() else {
        return Ok(());
    };
    for (k, v) in obj {
        match v {
            Value::Array(runs) => {
                writeln!(out, "runs:")?;
                writeln!(
                    out,
                    "  {:<14}{:>12}{:>14}{:>14}{:>8}{:>12}  digest",
                    "name", "sim [s]", "max r [m]", "max tilt", "ok", "× realtime"
                )?;
                for r in runs {
                    writeln!(
                        out,
                        "  {:<14}{:>12.3}{:>14.4e}{:>14.4e}{:>8}{:>12.1}  {}",
                        r["name"].as_str().unwrap_or("?"),
                        r["simulated_s"].as_f64().unwrap_or(f64::NAN),
                        r["max_radial_displacement_m"].as_f64().unwrap_or(f64::NAN),
                        r["max_tilt_rad"].as_f64().unwrap_or(f64::NAN),
                        r["within_limits"].as_bool().unwrap_or(false),
                        r["sim_s_per_wall_s"].as_f64().unwrap_or(f64::NAN),
                        r["digest"]
                            .as_str()
                            .map_or("", |d| d.get(..16).unwrap_or(d)),
                    )?;
                }
            }
            Value::Number(n) => {
                let f = n.as_f64().unwrap_or(f64::NAN);
                if n.is_u64() {
                    writeln!(out, "{k:<34} {n}")?;
                } else {
                    writeln!(out, "{k:<34} {f:.6e}")?;
                }
            }
            other => writeln!(out, "{k:<34} {other}")?,
        }
    }
    Ok(())
}
