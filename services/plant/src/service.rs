//! The plant integrator service: the [`Plant`] behind iceoryx2, paced by the
//! run's mode (see ARCHITECTURE.md, "Timing model").
//!
//! - `realtime`: the plant is the clock master. At each absolute deadline k·T it
//!   applies the newest command (zero-order hold), publishes sensor frame k, integrates
//!   to (k+1)·T, publishes the truth, then busy-polls briefly for the command answering
//!   frame k. A command for tick k that has not arrived by deadline k+1 is a deadline
//!   miss: the previous command is held, and after `safe_state_after_ticks` misses in
//!   a row the plant applies its safe state (zero currents).
//! - `lockstep`: the plant publishes frame k and waits for the command answering it
//!   before integrating to k+1, so the run is bit-exact for a seed.
//!
//! The plant owns the namespace: it creates every stream with `create()` and
//! refuses to start if one exists already (naming the attributes that differ). It
//! starts its clock only once a controller has announced itself on the handshake
//! stream with the launcher's nonce and a matching contract; from then on it applies
//! commands only from that controller's command publisher (the publisher id in each
//! sample's header): any other publisher's command is rejected and counted. Every
//! applied command is checked first: a non-finite value rejects it (handled like a
//! missed command), currents beyond the thermal limit are scaled down as a vector.
//!
//! Nothing in the loop allocates, locks, formats or does I/O: histograms are
//! preallocated, samples are copied into loaned shared memory, the digest hashes a
//! stack array.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use maglev_runtime::config::{Mode, RtSection, RunSection};
use maglev_runtime::histlog::{HistLog, HistLogs};
use maglev_runtime::ipc::{Factory, Pub, Sub};
use maglev_runtime::stats::{BoundController, PlantFigures, PlantStats};
use maglev_runtime::telemetry::Telemetry;
use maglev_runtime::{PeriodicTimer, Termination, ipc, now_ns, rt};
use maglev_types::{
    CanonicalBuf, Described, Event, Handshake, LoopStats, Machine, Stamped, Stream, TruthWire,
    event_kind, fixed_to_string, refusal, runner, service_id,
};
use serde::Deserialize;
use sha2::{Digest, Sha256};

use crate::model::{Command, Sensor, Truth};
use crate::{Answer, CommandCheck, Decision, Hold, Maxima, PlantModel};
use maglev_types::MachineKind;

/// The part of a run config file the plant reads.
#[derive(Debug, Clone, Default, Deserialize, serde::Serialize)]
#[serde(default)]
pub struct PlantFile<C> {
    /// `machine`: which plant model `[plant]` configures.
    pub machine: MachineKind,
    /// `[run]`.
    pub run: RunSection,
    /// `[plant]`: the model's configuration.
    pub plant: C,
    /// `[rt]`.
    pub rt: RtSection,
}

/// Options of one plant service run: the command line of `maglev plant`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct PlantOptions {
    /// Run config file (TOML with `[run]`, `[plant]`, `[rt.plant]`); defaults apply without.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// iceoryx2 namespace (overrides `[run] namespace`): services `maglev/NS/…`.
    #[arg(long, value_name = "NS")]
    pub namespace: Option<String>,
    /// Control ticks to run, 100 µs each at 10 kHz (overrides [run] ticks).
    #[arg(long)]
    pub ticks: Option<u64>,
    /// realtime (the plant is the clock master) or lockstep (waits for each
    /// command); overrides [run] mode.
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// Seed of every random source (overrides [run] seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Make any refused real-time request (affinity, SCHED_FIFO, mlockall) fatal.
    #[arg(long)]
    pub require_rt: bool,
    /// Write the service's stats as JSON to this file at exit.
    #[arg(long, value_name = "PATH")]
    pub stats: Option<PathBuf>,
    /// Sensor subscribers (controller, logger) to wait for before starting the clock.
    #[arg(long, default_value_t = 1)]
    pub wait_for_subscribers: usize,
    /// Write HdrHistogram interval logs (.hlog) and percentile distributions (.hgrm)
    /// of jitter, execution time and the closed-loop latencies into DIR
    /// (`plant-latency`: frame publish to the plant seeing the command; `plant-response`:
    /// frame publish to the controller's command publish, from the command's stamp;
    /// `plant-hop`: command publish to the plant seeing it, measured while the plant
    /// was polling).
    #[arg(long, value_name = "DIR")]
    pub hist_dir: Option<PathBuf>,
    /// Bind only a controller whose handshake carries this nonce (the launcher
    /// passes the same number to the controller in MAGLEV_NONCE). Unset: the first
    /// controller that announces itself.
    #[arg(long, value_name = "N")]
    pub nonce: Option<u64>,
    /// Fault injection for the tests of the verdict path: publish a NaN position in
    /// the truth of tick N (the state itself stays finite). Hidden.
    #[arg(long, value_name = "N", hide = true, env = "MAGLEV_INJECT_NAN_AT_TICK")]
    pub inject_nan_at_tick: Option<u64>,
}

impl<C: maglev_runtime::validate::Validate> maglev_runtime::validate::Validate for PlantFile<C> {
    fn validate(&self, c: &mut maglev_runtime::validate::Checker) {
        c.table("run", |t| self.run.validate(t));
        c.table("plant", |t| self.plant.validate(t));
        c.table("rt", |t| self.rt.validate(t));
    }
}

/// Loads `machine`, `[run]`, `[plant]`, `[rt]` from `path` (missing tables take
/// defaults) and checks every range, with the loader every service shares.
pub fn load_file<C: crate::ModelConfig>(path: Option<&PathBuf>) -> Result<PlantFile<C>> {
    Ok(maglev_runtime::validate::load::<PlantFile<C>>(
        path.map(PathBuf::as_path),
    )?)
}

/// Wall-clock interval of the histogram logs and loop statistics, ns.
const HOUSEKEEPING_NS: u64 = 1_000_000_000;
/// While in the safe state: how often the plant checks whether the controller is
/// gone and whether a successor announced itself, ns.
const CONTROLLER_CHECK_NS: u64 = 10_000_000;
/// "Levitated" after a fault: the CM within this distance of the centred pose
/// radially and axially, and the shaft within it at the touchdown planes, m.
pub const RELEVITATED_WITHIN_M: f64 = 1e-4;
/// ... for this long without a break, s.
pub const RELEVITATED_FOR_S: f64 = 0.05;
/// Re-levitation times kept for the report.
const MAX_RELEVITATIONS: usize = 64;

/// Least time between two events of one rejection kind, ns (the first is always
/// published; a flood of bad commands must not flood the events stream).
const REJECTION_EVENT_GAP_NS: u64 = 1_000_000_000;

/// The controller the plant accepted.
#[derive(Debug, Clone)]
struct Bound {
    hello: Handshake,
    id: u128,
}

/// Counters and rate limiting of one rejection kind.
#[derive(Debug, Clone, Copy, Default)]
struct Rejections {
    count: u64,
    last_event_ns: u64,
}

impl Rejections {
    /// Counts one; returns whether to publish an event now.
    #[inline]
    fn note(&mut self, now: u64) -> bool {
        self.count += 1;
        if self.count == 1 || now.saturating_sub(self.last_event_ns) >= REJECTION_EVENT_GAP_NS {
            self.last_event_ns = now;
            true
        } else {
            false
        }
    }
}

/// Everything the loop touches, allocated before it starts.
struct Loop<'a, M: PlantModel> {
    run: &'a RunSection,
    plant: M,
    /// The plant's control period, ns.
    period_ns: u64,
    sensor_pub: Pub<Sensor<M>>,
    truth_pub: Pub<Truth<M>>,
    command_sub: Sub<Command<M>>,
    hello_sub: Sub<Handshake>,
    /// Sensor frames and truth samples iceoryx2 refused to send.
    send_failures: u64,
    command_svc: &'a Factory<Command<M>>,
    term: &'a Termination,
    tel: Telemetry,
    jitter: HistLog,
    exec: HistLog,
    latency: HistLog,
    response: HistLog,
    hop: HistLog,
    /// When the plant started polling for the current tick's answer (realtime), ns.
    poll_start_ns: u64,
    hasher: Sha256,
    canonical: CanonicalBuf,
    bound_id: u128,
    bound_pid: u32,
    /// The announcement of the bound controller (the last one, after a re-binding).
    bound_hello: Handshake,
    /// The nonce a controller must announce (`--nonce`), if any.
    nonce: Option<u64>,
    /// Times a controller was bound (1 + re-bindings after a loss).
    bindings: u64,
    /// Times the bound controller was lost.
    losses: u64,
    /// The first loss, tick.
    first_lost_at: Option<u64>,
    /// Next check for a lost controller or a successor while in the safe state, ns.
    next_controller_check_ns: u64,
    /// A recovery episode: the tick of the last command applied before the safe
    /// state, until the rotor is levitated again.
    episode_start: Option<u64>,
    /// Ticks in a row the rotor has been levitated during an episode.
    levitated_for: u64,
    /// Ticks the rotor must stay levitated to count as re-levitated (50 ms).
    relevitate_ticks: u64,
    /// Seconds from each episode's start to re-levitation (the first ones).
    relevitations: [f64; MAX_RELEVITATIONS],
    /// Episodes ended by re-levitation.
    n_relevitations: usize,
    misses: u64,
    hold: Hold,
    safe_state_ticks: u64,
    in_safe_state: bool,
    frames: u64,
    truths: u64,
    commands: u64,
    future_tick_commands: u64,
    rejected: Rejections,
    invalid: Rejections,
    clamped: Rejections,
    late_announcements: u64,
    controller_lost_at: Option<u64>,
    /// First tick whose truth or sensor frame held a NaN or infinity.
    non_finite_at: Option<u64>,
    /// Tick whose published truth gets a NaN position (fault injection, tests only).
    inject_nan_at: u64,
    /// Touchdowns seen (rate-limits the touchdown events by wall time).
    touchdowns: Rejections,
    /// Whether the last touchdown's event was published (its liftoff is then too).
    touchdown_published: bool,
    /// Tick at which the current contact began.
    contact_since: u64,
    overruns: u64,
    /// The run's largest excursions (NaN once non-finite).
    maxima: Maxima,
    next_housekeeping_ns: u64,
}

/// A readable line about a controller's announcement.
fn describe(h: &Handshake) -> String {
    format!(
        "pid {}, runner {} ({}), contract v{}, sensor `{}` ({} B), command `{}` ({} B)",
        h.pid,
        runner::name(h.runner),
        fixed_to_string(&h.runner_name),
        h.contract_version,
        fixed_to_string(&h.sensor_type_name),
        h.sensor_type_size,
        fixed_to_string(&h.command_type_name),
        h.command_type_size,
    )
}

/// Publishes `handshake_refused` for `h` with the `refusal` code `why`.
fn refuse(tel: &mut Telemetry, h: &Handshake, why: u32) {
    tel.event(
        event_kind::HANDSHAKE_REFUSED,
        0,
        0,
        f64::from(h.pid),
        [u64::from(why), 0, 0, 0],
    );
}

/// Runs the plant service until its ticks are done or SIGINT/SIGTERM; returns its
/// stats (also written to `opts.stats`). The config's `machine` picks the model.
pub fn run(opts: &PlantOptions) -> Result<PlantStats> {
    let kind = crate::registry::machine_of(opts.config.as_deref())?;
    crate::with_model!(kind, M => run_model::<M>(opts))
}

/// [`run`] for the plant model `M`.
#[expect(
    clippy::too_many_lines,
    reason = "to be split (issue 19): over the 150-line limit"
)]
pub fn run_model<M: PlantModel>(opts: &PlantOptions) -> Result<PlantStats> {
    let mut file = load_file::<M::Config>(opts.config.as_ref())?;
    let r = &mut file.run;
    if let Some(ns) = &opts.namespace {
        r.namespace = ns.clone();
    }
    if let Some(t) = opts.ticks {
        r.ticks = t;
    }
    if let Some(m) = opts.mode {
        r.mode = m;
    }
    if let Some(s) = opts.seed {
        r.seed = s;
    }
    r.require_rt |= opts.require_rt;
    let run = file.run.clone();
    let plant = M::new(&file.plant, run.seed).context("building the plant model")?;
    let machine = &M::Machine::DESC;
    let period_ns = (plant.period_s() * 1e9).round() as u64;
    let term = Termination::install().context("installing signal handlers")?;
    ipc::quiet_iceoryx();
    let node = ipc::node("maglev-plant")?;
    let ns = run.namespace.as_str();
    // The plant owns the namespace: it creates every stream, and refuses to start if
    // one exists already. The handshake stream and its subscriber come first, so
    // that no announcement can precede the subscriber.
    let hello_svc = ipc::create_stream::<Handshake>(&node, ns, Stream::Handshake)?;
    let hello_sub = ipc::subscriber(&hello_svc, ns, Stream::Handshake)?;
    let sensor_svc = ipc::create_stream::<Sensor<M>>(&node, ns, Stream::Sensor)?;
    let command_svc = ipc::create_stream::<Command<M>>(&node, ns, Stream::Command)?;
    let truth_svc = ipc::create_stream::<Truth<M>>(&node, ns, Stream::Truth)?;
    let stats_svc = ipc::create_stream::<LoopStats>(&node, ns, Stream::Stats)?;
    let events_svc = ipc::create_stream::<Event>(&node, ns, Stream::Events)?;
    let sensor_pub = ipc::publisher(&sensor_svc, ns, Stream::Sensor, "plant")?;
    let truth_pub = ipc::publisher(&truth_svc, ns, Stream::Truth, "plant")?;
    let command_sub = ipc::subscriber(&command_svc, ns, Stream::Command)?;
    let mut tel = Telemetry::with(&stats_svc, &events_svc, ns, service_id::PLANT)?;
    // The histogram writer thread must start before this thread turns SCHED_FIFO.
    let (hist_logs, hists) = HistLogs::start(
        "plant",
        &["jitter", "exec", "latency", "response", "hop"],
        opts.hist_dir.as_deref(),
        now_ns(),
    )?;
    let [jitter, exec, latency, response, hop]: [HistLog; 5] = hists
        .try_into()
        .map_err(|_| anyhow::anyhow!("histogram set of the wrong size"))?;
    let spec = maglev_runtime::config::effective_spec(&file.rt.plant.spec, run.mode);
    let grant = rt::apply("plant", &spec, run.require_rt)?;
    tel.started(&grant);

    // Wait for the controller's announcement (and its command publisher) and for the
    // expected subscribers; only then does the clock start.
    let want_subs = opts.wait_for_subscribers.max(1);
    let timeout_ms = run.connect_timeout_ms;
    let connect_deadline = now_ns().saturating_add(timeout_ms.saturating_mul(1_000_000));
    let mut bound: Option<Bound> = None;
    let mut subscribers_ready = false;
    while now_ns() < connect_deadline && !term.requested() {
        while let Some(h) = ipc::receive(&hello_sub)? {
            if let Err(r) = h.validate(machine, opts.nonce) {
                refuse(&mut tel, &h, r.reason);
                if r.reason == refusal::CONTRACT_MISMATCH {
                    bail!(
                        "contract mismatch with the controller (pid {}, runner {}): {}",
                        h.pid,
                        runner::name(h.runner),
                        r.detail
                    );
                }
                tracing::warn!("plant: refused an announcement ({}): {r}", describe(&h));
                continue;
            }
            if bound.is_some() {
                refuse(&mut tel, &h, refusal::ALREADY_BOUND);
                tracing::warn!(
                    "plant: a second controller announced itself ({}); refused",
                    describe(&h)
                );
                continue;
            }
            let id = h.publisher_id();
            let [lo, hi] = maglev_types::split_u128(id);
            tel.event(
                event_kind::CONTROLLER_BOUND,
                0,
                0,
                f64::from(h.pid),
                [u64::from(h.runner), u64::from(h.contract_version), lo, hi],
            );
            tracing::info!("plant: bound the controller {}", describe(&h));
            bound = Some(Bound { hello: h, id });
        }
        subscribers_ready = ipc::subscriber_count(&sensor_svc) >= want_subs
            && ipc::subscriber_count(&truth_svc) + 1 >= want_subs;
        if let Some(b) = &bound
            && ipc::has_publisher(&command_svc, b.id)
            && subscribers_ready
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    if term.requested() {
        bail!("interrupted while waiting for the controller");
    }
    let Some(bound) = bound else {
        bail!(
            "no controller announced itself on maglev/{ns}/handshake within {timeout_ms} ms (connect_timeout_ms): \
             a controller must open the plant's streams and publish its Handshake before the plant starts \
             (see docs/controllers.md)"
        );
    };
    if !ipc::has_publisher(&command_svc, bound.id) {
        bail!(
            "the controller that announced itself ({}) has no command publisher on maglev/{ns}/command",
            describe(&bound.hello)
        );
    }
    if !subscribers_ready {
        tracing::warn!(
            "plant: fewer than {want_subs} sensor subscribers after {timeout_ms} ms (the logger?); starting anyway"
        );
    }
    for r in [
        ipc::update_connections(&sensor_pub),
        ipc::update_connections(&truth_pub),
        ipc::update_connections(&command_sub),
        tel.update_connections(),
    ] {
        if let Err(e) = r {
            tracing::warn!("plant: {e}; the loop will retry on each send");
        }
    }
    let mut lp = Loop {
        run: &run,
        maxima: Maxima::of(&plant),
        relevitate_ticks: (RELEVITATED_FOR_S / plant.period_s()).ceil() as u64,
        plant,
        period_ns,
        sensor_pub,
        truth_pub,
        command_sub,
        hello_sub,
        send_failures: 0,
        command_svc: &command_svc,
        term: &term,
        tel,
        jitter,
        exec,
        latency,
        response,
        hop,
        poll_start_ns: u64::MAX,
        hasher: Sha256::new(),
        canonical: CanonicalBuf::default(),
        bound_id: bound.id,
        bound_pid: bound.hello.pid,
        bound_hello: bound.hello,
        nonce: opts.nonce,
        bindings: 1,
        losses: 0,
        first_lost_at: None,
        next_controller_check_ns: 0,
        episode_start: None,
        levitated_for: 0,
        relevitations: [0.0; MAX_RELEVITATIONS],
        n_relevitations: 0,
        misses: 0,
        hold: Hold::new(run.safe_state_after_ticks),
        safe_state_ticks: 0,
        in_safe_state: false,
        frames: 0,
        truths: 0,
        commands: 0,
        future_tick_commands: 0,
        rejected: Rejections::default(),
        invalid: Rejections::default(),
        clamped: Rejections::default(),
        late_announcements: 0,
        controller_lost_at: None,
        non_finite_at: None,
        inject_nan_at: opts.inject_nan_at_tick.unwrap_or(u64::MAX),
        touchdowns: Rejections::default(),
        touchdown_published: false,
        contact_since: 0,
        overruns: 0,
        next_housekeeping_ns: now_ns() + HOUSEKEEPING_NS,
    };
    let started = now_ns();
    match run.mode {
        Mode::Realtime => lp.realtime(period_ns, file.rt.plant.wait)?,
        Mode::Lockstep => lp.lockstep()?,
    }
    let ended = now_ns();
    let wall_s = (ended - started) as f64 * 1e-9;
    let digest_bytes: [u8; 32] = lp.hasher.clone().finalize().into();
    let digest: String = digest_bytes.iter().map(|b| format!("{b:02x}")).collect();
    let final_stats = LoopStats {
        is_final: 1,
        digest: digest_bytes,
        ..lp.loop_stats()
    };
    lp.tel.stats(final_stats);
    let tick = lp.plant.tick();
    let sim_ns = lp.sim_ns();
    lp.tel
        .event(event_kind::SERVICE_STOP, tick, sim_ns, 0.0, [tick, 0, 0, 0]);
    let stale_ticks = lp.plant.stale_ticks();
    let sim_s = tick as f64 * lp.plant.period_s();
    let limits = lp.plant.limits();
    // NaN maxima (a non-finite state) compare false: NOT STABLE.
    // Any mechanical contact (a touchdown) is a limit violation.
    let contact = lp.plant.contact();
    let stable = crate::stable(
        &limits,
        &lp.maxima,
        lp.non_finite_at.is_some(),
        contact.contacts,
    );
    let lp_bound_hello = lp.bound_hello;
    let Loop {
        jitter,
        exec,
        latency,
        response,
        hop,
        misses,
        overruns,
        safe_state_ticks,
        frames,
        truths,
        commands,
        future_tick_commands,
        rejected,
        invalid,
        clamped,
        late_announcements,
        controller_lost_at,
        non_finite_at,
        send_failures,
        bindings,
        losses,
        first_lost_at,
        relevitations,
        n_relevitations,
        maxima,
        ..
    } = lp;
    if send_failures > 0 {
        tracing::warn!("plant: {send_failures} sensor/truth samples could not be sent");
    }
    for (what, n) in [
        (
            "from a publisher other than the bound controller",
            rejected.count,
        ),
        ("with a non-finite value", invalid.count),
        ("beyond the thermal limit (scaled down)", clamped.count),
    ] {
        if n > 0 {
            tracing::warn!("plant: {n} commands {what}");
        }
    }
    let p = hist_logs.finish(vec![jitter, exec, latency, response, hop], ended)?;
    let h = &lp_bound_hello;
    let controller = BoundController {
        pid: h.pid,
        runner: runner::name(h.runner).into(),
        name: fixed_to_string(&h.runner_name),
        contract_version: h.contract_version,
        command_publisher_id: format!("{:032x}", h.publisher_id()),
        lost_at_tick: first_lost_at.or(controller_lost_at),
        losses,
        bindings,
    };
    let excursions = machine.excursions.iter().enumerate();
    let extra = PlantFigures {
        machine: machine.name.into(),
        mode: run.mode.as_str().into(),
        namespace: run.namespace.clone(),
        seed: run.seed,
        ticks_requested: run.ticks,
        simulated_s: sim_s,
        wall_s,
        sim_s_per_wall_s: sim_s / wall_s.max(1e-12),
        digest,
        stale_ticks,
        safe_state_ticks,
        controller,
        frames_published: frames,
        truth_published: truths,
        send_failures,
        commands_received: commands,
        rejected_commands: rejected.count,
        invalid_commands: invalid.count,
        clamped_commands: clamped.count,
        future_tick_commands,
        refused_announcements_while_running: late_announcements,
        relevitation_s: relevitations[..n_relevitations].to_vec(),
        sensor_to_command_ns: p[2],
        frame_to_command_publish_ns: p[3],
        command_hop_ns: p[4],
        touchdowns: contact.contacts,
        touchdown_ticks: contact.contact_ticks,
        stable,
        non_finite_at_tick: non_finite_at,
        interrupted: term.requested(),
        excursions: excursions
            .clone()
            .map(|(i, e)| {
                (
                    e.name.to_string(),
                    Some(maxima.values[i]).filter(|v| v.is_finite()),
                )
            })
            .collect(),
        limits: excursions
            .map(|(i, e)| (e.name.to_string(), limits[i]))
            .collect(),
    };
    let stats = PlantStats {
        service: "plant".into(),
        pid: std::process::id(),
        rt: grant,
        ticks: tick,
        deadline_misses: misses,
        overruns,
        period_jitter_ns: p[0],
        exec_ns: p[1],
        extra,
    };
    // A participant that died (a SIGKILLed launcher, a crashed controller) still
    // holds its ports: the streams' owner removes them, so that nothing of the
    // namespace outlives the run.
    ipc::cleanup_dead_nodes_logged("plant");
    if let Some(p) = &opts.stats {
        stats
            .write(p)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(stats)
}

impl<M: PlantModel> Loop<'_, M> {
    fn loop_stats(&self) -> LoopStats {
        let tick = self.plant.tick();
        let mut s = LoopStats {
            service: service_id::PLANT,
            is_final: 0,
            tick,
            sim_time_ns: self.sim_ns(),
            publish_time_ns: 0,
            iterations: tick,
            deadline_misses: self.misses,
            overruns: self.overruns,
            stale_ticks: self.plant.stale_ticks(),
            safe_state_ticks: self.safe_state_ticks,
            published: self.frames,
            published_aux: self.truths,
            max_excursion: self.maxima.values,
            rejected_commands: self.rejected.count,
            invalid_commands: self.invalid.count,
            clamped_commands: self.clamped.count,
            future_tick_commands: self.future_tick_commands,
            ..LoopStats::default()
        };
        self.jitter.fill_jitter(&mut s);
        self.exec.fill_exec(&mut s);
        s
    }

    #[inline]
    fn sim_ns(&self) -> u64 {
        self.plant.tick().saturating_mul(self.period_ns)
    }

    /// About once a second: loop statistics out, histogram intervals rotated, late
    /// announcements refused, the controller's presence checked.
    #[inline]
    fn housekeeping(&mut self, now: u64) {
        // Without commands (the safe state): is the controller gone, and has a
        // successor announced itself? Every 10 ms, only then.
        if self.in_safe_state && now >= self.next_controller_check_ns {
            self.next_controller_check_ns = now + CONTROLLER_CHECK_NS;
            self.check_controller();
            if self.controller_lost_at.is_some() {
                self.rebind();
            }
        }
        if now < self.next_housekeeping_ns {
            return;
        }
        self.next_housekeeping_ns = now + HOUSEKEEPING_NS;
        let s = self.loop_stats();
        self.tel.stats(s);
        self.jitter.rotate(now);
        self.exec.rotate(now);
        self.latency.rotate(now);
        self.response.rotate(now);
        self.hop.rotate(now);
        while self.controller_lost_at.is_none()
            && let Ok(Some(h)) = ipc::receive(&self.hello_sub)
        {
            // The plant is bound already: anybody else announcing is refused.
            self.late_announcements += 1;
            let tick = self.plant.tick();
            let sim = self.sim_ns();
            self.tel.event(
                event_kind::HANDSHAKE_REFUSED,
                tick,
                sim,
                f64::from(h.pid),
                [u64::from(refusal::ALREADY_BOUND), 0, 0, 0],
            );
        }
        self.check_controller();
    }

    /// Publishes `controller_lost` once when the bound command publisher is gone, or
    /// the announced process is (a crashed process leaves its publisher behind in
    /// shared memory until its node is cleaned up). Two cheap checks: a walk of the
    /// stream's publisher table and `kill(pid, 0)`.
    #[inline]
    fn check_controller(&mut self) {
        if self.controller_lost_at.is_none()
            && (!ipc::has_publisher(self.command_svc, self.bound_id)
                || !rt::process_alive(self.bound_pid))
        {
            let tick = self.plant.tick();
            self.controller_lost_at = Some(tick);
            self.first_lost_at.get_or_insert(tick);
            self.losses += 1;
            // Off the hot path (once per loss): free the dead controller's ports, so
            // that a successor can create its command publisher.
            ipc::cleanup_dead_nodes();
            let sim = self.sim_ns();
            self.tel.event(
                event_kind::CONTROLLER_LOST,
                tick,
                sim,
                0.0,
                [self.losses, 0, 0, 0],
            );
        }
    }

    /// After a loss: binds the first valid announcement (magic, nonce, contract) of
    /// a successor, such as a controller the launcher restarted. Off the hot path:
    /// only in the safe state, every 10 ms.
    fn rebind(&mut self) {
        while let Ok(Some(h)) = ipc::receive(&self.hello_sub) {
            if let Some(reason) = h.refusal(&M::Machine::DESC, self.nonce) {
                refuse(&mut self.tel, &h, reason);
                continue;
            }
            let tick = self.plant.tick();
            let sim = self.sim_ns();
            let id = h.publisher_id();
            let [lo, hi] = maglev_types::split_u128(id);
            self.tel.event(
                event_kind::CONTROLLER_BOUND,
                tick,
                sim,
                f64::from(h.pid),
                [u64::from(h.runner), u64::from(h.contract_version), lo, hi],
            );
            self.bound_id = id;
            self.bound_pid = h.pid;
            self.bound_hello = h;
            self.bindings += 1;
            self.controller_lost_at = None;
            let _ = ipc::update_connections(&self.command_sub);
            break;
        }
    }

    /// During a recovery episode: re-levitated once the rotor has been within
    /// [`RELEVITATED_WITHIN_M`] of the centred pose, off the bearings and under
    /// control, for [`RELEVITATED_FOR_S`].
    #[inline]
    fn note_relevitation(&mut self, tick: u64, in_contact: bool) {
        let Some(start) = self.episode_start else {
            return;
        };
        let levitated =
            !self.in_safe_state && !in_contact && self.plant.levitated(RELEVITATED_WITHIN_M);
        self.levitated_for = if levitated { self.levitated_for + 1 } else { 0 };
        if self.levitated_for >= self.relevitate_ticks {
            let secs = tick.saturating_sub(start) as f64 * self.plant.period_s();
            if self.n_relevitations < MAX_RELEVITATIONS {
                self.relevitations[self.n_relevitations] = secs;
                self.n_relevitations += 1;
            }
            let sim = self.sim_ns();
            self.tel
                .event(event_kind::RELEVITATED, tick, sim, secs, [0; 4]);
            self.episode_start = None;
            self.levitated_for = 0;
        }
    }

    #[inline]
    fn set_safe_state(&mut self, on: bool, tick: u64) {
        if on != self.in_safe_state {
            self.in_safe_state = on;
            if on && self.commands > 0 && self.episode_start.is_none() {
                // Commands stopped (lost, stopped or crashed controller): the
                // episode runs from the last command applied.
                self.episode_start = Some(self.plant.truth().command_tick());
            }
            let kind = if on {
                event_kind::SAFE_STATE_ENTER
            } else {
                event_kind::SAFE_STATE_EXIT
            };
            let sim = self.sim_ns();
            self.tel.event(kind, tick, sim, 0.0, [0; 4]);
            if on {
                self.check_controller();
            }
        }
        if on {
            self.plant.apply_safe_state();
            self.safe_state_ticks += 1;
        }
    }

    /// Applies `cmd` (checked already); a non-finite current after the plant's own
    /// current noise puts the plant in its safe state, counted as such.
    #[inline]
    fn apply(&mut self, cmd: &Command<M>, tick: u64) {
        self.set_safe_state(false, tick);
        if !self.plant.apply(cmd) {
            self.in_safe_state = true;
            self.safe_state_ticks += 1;
        }
    }

    /// After each integrated period: digest, maxima, truth out.
    #[inline]
    fn after_advance(&mut self) {
        let mut truth = self.plant.truth();
        let tick = truth.tick();
        if tick == self.inject_nan_at {
            truth.poison();
            self.maxima.values[0] = f64::NAN;
        }
        self.hasher.update(self.canonical.of(&truth));
        self.maxima.include(Maxima::of_truth::<M>(&truth));
        if !truth.all_finite() {
            self.note_non_finite(tick);
        }
        let now = now_ns();
        self.note_contact(tick, now);
        let in_contact = self.plant.contact().in_contact;
        self.note_relevitation(tick, in_contact);
        truth.set_publish_time_ns(now);
        if ipc::try_send(&self.truth_pub, truth) {
            self.truths += 1;
        } else {
            self.send_failures += 1;
        }
    }

    /// Touchdown and liftoff: counted always, published for the first touchdown and
    /// then at most once a second (with the matching liftoff).
    #[inline]
    fn note_contact(&mut self, tick: u64, now: u64) {
        let c = self.plant.contact();
        let was = self.touchdowns.count < c.contacts || c.in_contact;
        if !was && !self.touchdown_published {
            return;
        }
        if self.touchdowns.count < c.contacts {
            // A new touchdown this tick.
            self.contact_since = tick;
            self.touchdown_published = self.touchdowns.note(now);
            if self.touchdown_published {
                let sim = self.sim_ns();
                let n = self.touchdowns.count;
                self.tel
                    .event(event_kind::TOUCHDOWN, tick, sim, 0.0, [n, 0, 0, 0]);
            }
        } else if !c.in_contact && self.touchdown_published {
            self.touchdown_published = false;
            let sim = self.sim_ns();
            let on = tick.saturating_sub(self.contact_since);
            self.tel
                .event(event_kind::LIFTOFF, tick, sim, 0.0, [on, 0, 0, 0]);
        }
    }

    /// The first non-finite value: an event, and NaN maxima (the verdict).
    #[inline]
    fn note_non_finite(&mut self, tick: u64) {
        if self.non_finite_at.is_none() {
            self.non_finite_at = Some(tick);
            self.maxima.poison();
            let sim = self.sim_ns();
            self.tel
                .event(event_kind::NON_FINITE_STATE, tick, sim, 0.0, [0; 4]);
        }
    }

    #[inline]
    fn publish_frame(&mut self) -> Sensor<M> {
        let mut frame = self.plant.sense();
        if !frame.all_finite() {
            self.note_non_finite(frame.tick());
        }
        frame.set_publish_time_ns(now_ns());
        if ipc::try_send(&self.sensor_pub, frame) {
            self.frames += 1;
        } else {
            self.send_failures += 1;
        }
        frame
    }

    /// Takes every queued command; rejects those of other publishers and those with
    /// non-finite values, scales those beyond the thermal limit, keeps the newest
    /// valid one (highest tick) in `newest`; returns what answered `tick`, recording
    /// the sensor-to-command latency of a valid answer.
    #[inline]
    fn drain(
        &mut self,
        tick: u64,
        frame_pub_ns: u64,
        newest: &mut Option<Command<M>>,
    ) -> Result<Answer> {
        let mut answer = Answer::None;
        while let Some((cmd, origin)) = ipc::receive_with_origin(&self.command_sub)? {
            let now = now_ns();
            if origin != self.bound_id && self.controller_lost_at.is_some() {
                // A successor may have announced itself since the last check.
                self.rebind();
            }
            if origin != self.bound_id {
                if self.rejected.note(now) {
                    let [lo, hi] = maglev_types::split_u128(origin);
                    let (t, sim) = (self.plant.tick(), self.sim_ns());
                    let n = self.rejected.count;
                    self.tel
                        .event(event_kind::COMMAND_REJECTED, t, sim, 0.0, [n, lo, hi, 0]);
                }
                continue;
            }
            self.commands += 1;
            let cmd = match self.plant.check(&cmd) {
                CommandCheck::Valid => cmd,
                CommandCheck::NonFinite => {
                    if self.invalid.note(now) {
                        let (t, sim) = (self.plant.tick(), self.sim_ns());
                        let n = self.invalid.count;
                        self.tel
                            .event(event_kind::COMMAND_INVALID, t, sim, 0.0, [n, 0, 0, 0]);
                    }
                    if cmd.tick() == tick && answer == Answer::None {
                        answer = Answer::Invalid;
                    }
                    continue;
                }
                CommandCheck::Clamped(c, peak) => {
                    if self.clamped.note(now) {
                        let (t, sim) = (self.plant.tick(), self.sim_ns());
                        let n = self.clamped.count;
                        self.tel
                            .event(event_kind::COMMAND_CLAMPED, t, sim, peak, [n, 0, 0, 0]);
                    }
                    c
                }
            };
            let (cmd_tick, cmd_pub) = (cmd.tick(), cmd.publish_time_ns());
            if cmd_tick == tick {
                answer = Answer::Valid;
                self.latency.record(now.saturating_sub(frame_pub_ns));
                // The true round trip, from the command's own stamp, and the hop back
                // when the plant was already polling as the command was published.
                if cmd_pub >= frame_pub_ns {
                    self.response.record(cmd_pub - frame_pub_ns);
                    if cmd_pub >= self.poll_start_ns {
                        self.hop.record(now.saturating_sub(cmd_pub));
                    }
                }
            } else if cmd_tick > tick {
                self.future_tick_commands += 1;
                continue;
            }
            if newest.is_none_or(|n| cmd_tick >= n.tick()) {
                *newest = Some(cmd);
            }
        }
        Ok(answer)
    }

    /// Applies what answered the previous frame: the newest valid command (held if
    /// this tick's answer was missing or invalid), or the safe state after
    /// `safe_state_after_ticks` ticks without a valid answer in a row.
    #[inline]
    fn decide(&mut self, k: u64, answer: Answer, newest: Option<Command<M>>) {
        let decision = self.hold.decide(answer, newest.is_some());
        if answer == Answer::None {
            self.misses += 1;
            let sim = self.sim_ns();
            let a = [self.hold.stale_in_a_row, 0, 0, 0];
            self.tel
                .event(event_kind::DEADLINE_MISS, k.saturating_sub(1), sim, 0.0, a);
        }
        match (decision, newest) {
            (Decision::Apply { fresh }, Some(cmd)) => {
                self.apply(&cmd, k);
                if !fresh {
                    self.plant.count_stale();
                }
            }
            _ => self.set_safe_state(true, k),
        }
    }

    fn realtime(&mut self, period_ns: u64, wait: maglev_runtime::WaitStrategy) -> Result<()> {
        let mut timer = PeriodicTimer::new(now_ns() + 1_000_000, period_ns, wait);
        let mut newest: Option<Command<M>> = None;
        let mut answer_prev = Answer::Valid;
        let mut frame_pub_ns = 0u64;
        for k in 0..self.run.ticks {
            if self.term.requested() {
                break;
            }
            let wake = timer.wait();
            self.jitter.record(wake.jitter_ns());
            if wake.skipped > 0 {
                self.overruns += wake.skipped;
                let sim = self.sim_ns();
                self.tel
                    .event(event_kind::OVERRUN, k, sim, 0.0, [wake.skipped, 0, 0, 0]);
            }
            let t0 = wake.actual_ns;
            if k > 0 {
                // Late answers to frame k-1 that arrived after the poll window.
                answer_prev = self
                    .drain(k - 1, frame_pub_ns, &mut newest)?
                    .max_with(answer_prev);
                self.decide(k, answer_prev, newest);
            } else {
                // Tick 0: no command can exist before the first frame.
                self.set_safe_state(true, k);
            }
            let frame = self.publish_frame();
            frame_pub_ns = frame.publish_time_ns();
            self.plant.advance();
            self.after_advance();
            let done = now_ns();
            self.exec.record(done - t0);
            self.housekeeping(done);
            // Busy-poll a short window for the answer, then sleep to the next deadline.
            let poll_end = (frame_pub_ns + self.run.command_poll_us * 1000)
                .min(timer.next_deadline().saturating_sub(5_000));
            answer_prev = Answer::None;
            self.poll_start_ns = now_ns();
            loop {
                let a = self.drain(k, frame_pub_ns, &mut newest)?;
                answer_prev = a.max_with(answer_prev);
                if answer_prev == Answer::Valid || now_ns() >= poll_end {
                    break;
                }
                std::hint::spin_loop();
            }
            // Not polling any more: a command published from now on waits for the
            // next tick, and its wait is no hop.
            self.poll_start_ns = u64::MAX;
        }
        Ok(())
    }

    fn lockstep(&mut self) -> Result<()> {
        let timeout_ns = self.run.lockstep_timeout_ms.saturating_mul(1_000_000);
        let mut newest: Option<Command<M>> = None;
        for k in 0..self.run.ticks {
            if self.term.requested() {
                break;
            }
            let t0 = now_ns();
            let frame_pub_ns = self.publish_frame().publish_time_ns();
            // Once the controller is lost the plant stops waiting and runs on in its
            // safe state.
            let give_up = if self.controller_lost_at.is_some() {
                frame_pub_ns
            } else {
                frame_pub_ns + timeout_ns
            };
            let mut answer = Answer::None;
            let exec_before_wait = now_ns() - t0;
            self.poll_start_ns = now_ns();
            loop {
                answer = self.drain(k, frame_pub_ns, &mut newest)?.max_with(answer);
                if answer != Answer::None || self.term.requested() || now_ns() >= give_up {
                    break;
                }
                std::thread::yield_now();
            }
            let t1 = now_ns();
            if answer == Answer::None && self.term.requested() {
                // Stopped while waiting: tick k is not done (it is neither a miss nor
                // a safe-state tick), so the digest covers exactly the ticks done.
                break;
            }
            if answer == Answer::None {
                // A timeout is not held over: the safe state at once.
                self.misses += 1;
                self.hold.stale_in_a_row = self.hold.safe_after.saturating_add(1);
                self.set_safe_state(true, k);
                if self.controller_lost_at.is_none() {
                    // Off the hot path (only after a timeout): reap crashed peers, then
                    // see whether the bound controller is still there.
                    ipc::cleanup_dead_nodes();
                    self.check_controller();
                    if self.controller_lost_at.is_some() {
                        tracing::warn!(
                            "plant: tick {k}: the controller is gone; continuing in the safe state"
                        );
                    }
                }
            } else {
                // A valid or invalid answer to frame k, for the period k → k+1.
                self.decide(k, answer, newest);
            }
            self.plant.advance();
            self.after_advance();
            let done = now_ns();
            self.exec.record(exec_before_wait + (done - t1));
            self.housekeeping(done);
        }
        Ok(())
    }
}

/// Fails unless `path` exists (for config files given on the command line).
pub fn require_file(path: &std::path::Path) -> Result<()> {
    if !path.is_file() {
        bail!("config file {} does not exist", path.display());
    }
    Ok(())
}
