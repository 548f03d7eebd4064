//! The run-level configuration every service reads from the run's config file:
//! mode, namespace, length, seed, and the real-time settings of each service.
//!
//! A run config file is TOML with (all optional) top-level tables `[run]`, `[plant]`,
//! `[controller]` and `[rt.plant]`, `[rt.controller]`, `[rt.logger]`; each service
//! reads the tables it needs and ignores the others.

use serde::{Deserialize, Serialize};

use crate::rt::RtSpec;
use crate::timer::{WaitKind, WaitStrategy};
pub use crate::units::{Seconds, de_ms, de_us, parse_duration_s};
use crate::validate::{Checker, Validate};

/// Most ticks a run may ask for: 10 days at 10 kHz (≥ 24 h at up to 100 kHz).
pub const MAX_TICKS: u64 = 8_640_000_000;
/// Longest run, s: 10 days (the tick cap at 10 kHz).
pub const MAX_DURATION_S: f64 = 864_000.0;

/// Largest stack prefault, KiB (the services' threads have 8 MiB stacks; prefaulting
/// more than they have overflows them).
pub const MAX_PREFAULT_STACK_KIB: usize = 4096;

/// How the plant paces the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// The plant is the clock master: a sensor frame every period on absolute
    /// deadlines; commands applied at the next step boundary (zero-order hold).
    #[default]
    Realtime,
    /// The plant waits for the command answering tick k before integrating to k+1:
    /// bit-exact for a seed, as fast as the loop allows.
    Lockstep,
}

impl Mode {
    /// Name used in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        }
    }
}

/// `[run]`: what every service must agree on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunSection {
    /// iceoryx2 service namespace: services are `maglev/<namespace>/…`. Default
    /// `default`.
    pub namespace: String,
    /// Pacing. Default `realtime`.
    pub mode: Mode,
    /// Control ticks the plant runs (period 1/control_rate); 1 to 8.64·10⁹ (10 days at
    /// 10 kHz). Default 50 000 (5 s).
    pub ticks: u64,
    /// Seed of every random source: 0 to 2⁶³−1 (a TOML integer). Default 1.
    pub seed: u64,
    /// Any refused RT request is fatal. Default false (warn loudly).
    pub require_rt: bool,
    /// Realtime mode: consecutive ticks without a fresh command after which the plant
    /// switches to its safe state (zero currents), ticks; 1 to 1 000 000. Default 100
    /// (10 ms).
    pub safe_state_after_ticks: u64,
    /// Lockstep mode: the longest wall time the plant's loop may take, ms (or a
    /// string: "10min"); 0 (no limit) to 864 000 000 (10 days). Reaching it *ends*
    /// the run at the tick it reached (status "ended by the wall-clock limit",
    /// exit status 3): a lockstep plant waits for each answer as long as the bound
    /// controller lives, and no tick ever depends on elapsed time. Default 0.
    #[serde(deserialize_with = "de_ms")]
    pub lockstep_wall_limit_ms: u64,
    /// The key `lockstep_timeout_ms` of earlier versions, kept only to refuse it
    /// by name.
    #[serde(default, rename = "lockstep_timeout_ms", skip_serializing)]
    pub retired_lockstep_timeout_ms: Option<toml::Value>,
    /// Realtime mode: how long after publishing a frame the plant busy-polls for the
    /// answer before sleeping to the next deadline, µs (or a string: "40us");
    /// 0 to 10 000. Default 40.
    #[serde(deserialize_with = "de_us")]
    pub command_poll_us: u64,
    /// How long the plant waits at start for a controller to announce itself,
    /// ms (or a string: "5s"); 1 to 3 600 000. Without a controller by then the run
    /// fails. Default 5000.
    #[serde(deserialize_with = "de_ms")]
    pub connect_timeout_ms: u64,
    /// What the launcher does when the controller process fails during the run (a
    /// non-zero exit code or a signal, after the plant bound it): `never` (the
    /// plant runs on in its safe state, the rotor on its touchdown bearings) or
    /// `on-failure` (start it again; it re-attaches with a fresh handshake and the
    /// rotor lifts off). Default `never`.
    pub controller_restart: RestartPolicy,
    /// Most controller restarts in one run; 0 to 100 000. Default 3.
    pub controller_restart_max: u32,
    /// Delay before each restart, ms (or a string: "50ms"); 0 to 60 000. Default 20.
    #[serde(deserialize_with = "de_ms")]
    pub controller_restart_backoff_ms: u64,
    /// Once the fallback controller's answer was applied (`[[controllers]]` with
    /// `role = "fallback"`): `return` (the active one's answers are applied again
    /// as soon as it answers in time) or `switch` (the fallback stays applied).
    /// Default `return`.
    pub fallback_policy: crate::controllers::FallbackPolicy,
}

/// The most `[run] lockstep_wall_limit_ms` allows: 10 days, ms.
pub const MAX_WALL_LIMIT_MS: u64 = 864_000_000;

/// The most `[run] controller_restart_max` allows (a chaos soak's setting).
pub const MAX_CONTROLLER_RESTARTS: u32 = 100_000;

/// `[run] controller_restart`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never restart.
    #[default]
    Never,
    /// Restart a controller that exited with a failure or was killed.
    OnFailure,
}

/// Default of `[run] safe_state_after_ticks`: ticks without a valid command before
/// the plant applies its safe state (also the in-process kernel's, for scenarios
/// that have no `[run]` table).
pub const DEFAULT_SAFE_STATE_AFTER_TICKS: u64 = 100;

impl Default for RunSection {
    fn default() -> Self {
        RunSection {
            namespace: "default".into(),
            mode: Mode::Realtime,
            ticks: 50_000,
            seed: 1,
            require_rt: false,
            safe_state_after_ticks: DEFAULT_SAFE_STATE_AFTER_TICKS,
            lockstep_wall_limit_ms: 0,
            retired_lockstep_timeout_ms: None,
            command_poll_us: 40,
            connect_timeout_ms: 5000,
            controller_restart: RestartPolicy::Never,
            controller_restart_max: 3,
            controller_restart_backoff_ms: 20,
            fallback_policy: crate::controllers::FallbackPolicy::Return,
        }
    }
}

/// Real-time settings and wait strategy of one service.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServiceRt {
    /// Thread setup.
    #[serde(flatten)]
    pub spec: RtSpec,
    /// How the loop waits.
    pub wait: WaitStrategy,
}

/// The RT request a service actually makes in `mode`: lockstep is not timed and its
/// peers poll by yielding, which under SCHED_FIFO would starve the normal-priority
/// logger sharing the core, so lockstep keeps SCHED_OTHER (pinning and mlockall
/// stay).
pub fn effective_spec(spec: &RtSpec, mode: Mode) -> RtSpec {
    match mode {
        Mode::Realtime => *spec,
        Mode::Lockstep => RtSpec {
            priority: 0,
            ..*spec
        },
    }
}

/// `[rt]`: the three services. The two-core default: plant and logger on core 0
/// (logger at normal priority), controller on core 1. A partial table (say
/// `[rt.plant]` with only `core = 1`) changes only the keys it names: the others
/// keep that service's own defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RtSection {
    /// Plant: core 0, SCHED_FIFO 80, hybrid wait spinning the last 30 µs.
    pub plant: ServiceRt,
    /// Controller: core 1, SCHED_FIFO 80, hybrid wait spinning from 50 µs before the
    /// next frame is due.
    pub controller: ServiceRt,
    /// Logger: core 0, SCHED_OTHER, sleeps between polls.
    pub logger: ServiceRt,
    /// The bridges of `maglev run --via-zenoh` (their `[bridge.rt]`): the whole
    /// bridge process, its polling thread and Zenoh's threads alike. Default core
    /// 1 (the controller's), SCHED_FIFO 90 in realtime, SCHED_OTHER in lockstep:
    /// above the controller's 80, so that a sample preempts its spin window, and
    /// off the plant's core, whose timing it would otherwise spoil. The
    /// placements measured are in ARCHITECTURE.md ("Beyond one host").
    pub bridge: RtSpec,
    /// Which services' `core` the config set (plant, controller, logger, bridge):
    /// only those are pinned in lockstep ([`RtSection::settle`]).
    #[serde(skip)]
    pub core_given: [bool; 4],
}

impl RtSection {
    /// The placement for `mode`: in lockstep a service whose `core` the config did
    /// not set runs unpinned, so that lockstep runs on a many-core host spread
    /// over its cores instead of piling onto cores 0 and 1 (the two sides wait
    /// for each other, so no pinning is needed for the trajectory); realtime
    /// keeps the pinned defaults (the launcher keeps unpinned services off the
    /// cores pinned runs hold: `launcher/cores.rs`). Idempotent: afterwards every
    /// `core` counts as given (a config written out keeps the placement that
    /// runs).
    pub fn settle(&mut self, mode: Mode) {
        if mode == Mode::Lockstep {
            let specs = [
                &mut self.plant.spec,
                &mut self.controller.spec,
                &mut self.logger.spec,
                &mut self.bridge,
            ];
            for (spec, given) in specs.into_iter().zip(self.core_given) {
                if !given {
                    spec.core = None;
                }
            }
        }
        self.core_given = [true; 4];
    }
}

impl<'de> Deserialize<'de> for RtSection {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Partial {
            plant: Option<toml::Table>,
            controller: Option<toml::Table>,
            logger: Option<toml::Table>,
            bridge: Option<toml::Table>,
        }
        let p = Partial::deserialize(d)?;
        let def = RtSection::default();
        fn merge<T, E>(base: T, over: Option<toml::Table>, name: &str) -> Result<T, E>
        where
            T: Serialize + serde::de::DeserializeOwned,
            E: serde::de::Error,
        {
            let Some(over) = over else {
                return Ok(base);
            };
            let mut t = match toml::Value::try_from(base) {
                Ok(toml::Value::Table(t)) => t,
                _ => toml::Table::new(),
            };
            for (k, v) in over {
                match (t.get_mut(&k), v) {
                    (Some(toml::Value::Table(b)), toml::Value::Table(o)) => b.extend(o),
                    (_, v) => {
                        t.insert(k, v);
                    }
                }
            }
            toml::Value::Table(t)
                .try_into::<T>()
                .map_err(|e| E::custom(format!("[rt.{name}]: {}", e.message())))
        }
        let given = |t: &Option<toml::Table>| t.as_ref().is_some_and(|t| t.contains_key("core"));
        let core_given = [
            given(&p.plant),
            given(&p.controller),
            given(&p.logger),
            given(&p.bridge),
        ];
        Ok(RtSection {
            core_given,
            plant: merge::<_, D::Error>(def.plant, p.plant, "plant")?,
            controller: merge::<_, D::Error>(def.controller, p.controller, "controller")?,
            logger: merge::<_, D::Error>(def.logger, p.logger, "logger")?,
            bridge: merge::<_, D::Error>(def.bridge, p.bridge, "bridge")?,
        })
    }
}

impl Default for RtSection {
    fn default() -> Self {
        let rt = |core, priority| RtSpec {
            core: Some(core),
            priority,
            ..RtSpec::default()
        };
        RtSection {
            plant: ServiceRt {
                spec: rt(0, 80),
                wait: WaitStrategy::default(),
            },
            controller: ServiceRt {
                spec: rt(1, 80),
                wait: WaitStrategy {
                    kind: WaitKind::Hybrid,
                    spin_us: 50,
                },
            },
            logger: ServiceRt {
                spec: rt(0, 0),
                wait: WaitStrategy {
                    kind: WaitKind::Sleep,
                    spin_us: 0,
                },
            },
            bridge: RtSpec {
                core: Some(1),
                priority: 90,
                ..RtSpec::default()
            },
            core_given: [false; 4],
        }
    }
}

impl RunSection {
    /// The first value of this section out of range among those the command line
    /// set, named by its option: `given` pairs each option (`--ticks`) with its
    /// key (`run.ticks`) and whether it was given.
    pub fn check_given(&self, given: &[(&str, &str, bool)]) -> Result<(), String> {
        let v = crate::validate::check(self, "run");
        for (opt, key, set) in given {
            if let Some(x) = v.iter().find(|x| *set && x.key == *key) {
                return Err(format!("{opt}: {x}"));
            }
        }
        Ok(())
    }
}

impl Validate for RunSection {
    fn validate(&self, c: &mut Checker) {
        let ns_ok = !self.namespace.is_empty()
            && self.namespace.len() <= 64
            && self
                .namespace
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_' || ch == '.');
        c.require(
            ns_ok,
            "namespace",
            format!("{:?}", self.namespace),
            "must be 1 to 64 characters of A-Z, a-z, 0-9, '-', '_', '.'",
        );
        c.int(
            "ticks",
            self.ticks,
            1,
            MAX_TICKS,
            " (at least one tick; at most 10 days at 10 kHz)",
        );
        c.int(
            "seed",
            self.seed,
            0,
            i64::MAX as u64,
            " (a TOML integer: at most 2⁶³−1)",
        );
        c.int(
            "safe_state_after_ticks",
            self.safe_state_after_ticks,
            1,
            1_000_000,
            " ticks",
        );
        c.int(
            "lockstep_wall_limit_ms",
            self.lockstep_wall_limit_ms,
            0,
            MAX_WALL_LIMIT_MS,
            " ms (0: no limit)",
        );
        c.require(
            self.retired_lockstep_timeout_ms.is_none(),
            "lockstep_timeout_ms",
            self.retired_lockstep_timeout_ms
                .as_ref()
                .map_or_else(String::new, ToString::to_string),
            "is gone: in lockstep the plant waits for each answer as long as the controller lives, \
             so no tick depends on the wall clock; to bound a run's wall time set \
             `run.lockstep_wall_limit_ms` (it ends the run, it never inserts a safe-state tick)",
        );
        c.int("command_poll_us", self.command_poll_us, 0, 10_000, " µs");
        c.int(
            "connect_timeout_ms",
            self.connect_timeout_ms,
            1,
            3_600_000,
            " ms",
        );
        let max = u64::from(self.controller_restart_max);
        c.int(
            "controller_restart_max",
            max,
            0,
            u64::from(MAX_CONTROLLER_RESTARTS),
            " restarts",
        );
        let backoff = self.controller_restart_backoff_ms;
        c.int("controller_restart_backoff_ms", backoff, 0, 60_000, " ms");
    }
}

impl Validate for RtSpec {
    fn validate(&self, c: &mut Checker) {
        let cpus = crate::rt::configured_cpus();
        if let Some(core) = self.core {
            c.require(
                core < cpus,
                "core",
                core,
                &format!("must be below the number of CPUs of this machine ({cpus})"),
            );
        }
        c.int(
            "priority",
            u64::from(self.priority),
            0,
            99,
            " (0 = SCHED_OTHER, 1-99 = SCHED_FIFO)",
        );
        c.int(
            "prefault_stack_kib",
            self.prefault_stack_kib as u64,
            0,
            MAX_PREFAULT_STACK_KIB as u64,
            " KiB",
        );
        c.int(
            "timer_slack_ns",
            self.timer_slack_ns,
            1,
            1_000_000_000,
            " ns",
        );
        c.require(
            self.cpu_dma_latency_us <= 1_000_000,
            "cpu_dma_latency_us",
            self.cpu_dma_latency_us,
            "must be at most 1000000 µs (negative: make no request)",
        );
    }
}

impl Validate for ServiceRt {
    fn validate(&self, c: &mut Checker) {
        self.spec.validate(c);
        c.table("wait", |w| {
            w.int("spin_us", self.wait.spin_us, 0, 1_000_000, " µs");
        });
    }
}

impl Validate for RtSection {
    fn validate(&self, c: &mut Checker) {
        c.table("plant", |t| self.plant.validate(t));
        c.table("controller", |t| self.controller.validate(t));
        c.table("logger", |t| self.logger.validate(t));
        c.table("bridge", |t| self.bridge.validate(t));
    }
}

/// The one range check of a run length (`--duration`, a scenario's `duration_s`,
/// a run config's `duration_s`, a soak's periods): above 0 s and at most
/// [`MAX_DURATION_S`] (10 days); `what` names the setting in the error.
pub fn check_duration_s(what: &str, d: f64) -> Result<f64, String> {
    if d > 0.0 && d <= MAX_DURATION_S {
        Ok(d)
    } else {
        Err(format!(
            "{what} must be a number of seconds above 0 and at most {MAX_DURATION_S} (10 days), got {d}"
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::validate::check;

    #[test]
    fn durations_take_units() {
        for (t, s) in [
            ("20", 20.0),
            ("0.5", 0.5),
            ("20s", 20.0),
            ("5min", 300.0),
            ("1h", 3600.0),
            ("1.5h", 5400.0),
            ("250ms", 0.25),
            ("100 us", 1e-4),
        ] {
            assert_eq!(parse_duration_s(t), Ok(s), "{t}");
        }
        for bad in ["", "fast", "5 minutes", "1e999", "nan"] {
            assert!(parse_duration_s(bad).is_err(), "{bad}");
        }
        #[derive(Deserialize)]
        struct F {
            d: Seconds,
        }
        let f: Result<F, _> = toml::from_str("d = \"5min\"");
        assert_eq!(f.map(|f| f.d), Ok(Seconds(300.0)));
        let f: Result<F, _> = toml::from_str("d = 7");
        assert_eq!(f.map(|f| f.d), Ok(Seconds(7.0)));
        let r: Result<RunSection, _> = toml::from_str(
            "connect_timeout_ms = \"2s\"\ncommand_poll_us = \"0.05ms\"\nlockstep_wall_limit_ms = \"5min\"\n",
        );
        let r = r.map(|r| {
            (
                r.connect_timeout_ms,
                r.command_poll_us,
                r.lockstep_wall_limit_ms,
            )
        });
        assert_eq!(r, Ok((2000, 50, 300_000)));
        let bad: Result<RunSection, _> = toml::from_str("connect_timeout_ms = \"2 weeks\"\n");
        assert!(bad.is_err());
    }

    #[test]
    fn a_partial_rt_table_keeps_the_services_other_defaults() {
        let rt: RtSection = match toml::from_str("[plant]\ncore = 1\n") {
            Ok(r) => r,
            Err(e) => unreachable!("{e}"),
        };
        assert_eq!(rt.plant.spec.core, Some(1));
        assert_eq!(
            rt.plant.spec.priority, 80,
            "the plant's own default priority"
        );
        assert_eq!(rt.controller, RtSection::default().controller);
        let bad: Result<RtSection, _> = toml::from_str("[plant]\nbogus = 1\n");
        assert!(bad.is_err());
    }

    #[test]
    fn out_of_range_values_are_named_with_their_range() {
        let mut rt = RtSection::default();
        rt.plant.spec.priority = 200;
        rt.plant.spec.prefault_stack_kib = 16384;
        rt.controller.spec.core = Some(64);
        let v = check(&rt, "rt");
        let keys: Vec<&str> = v.iter().map(|v| v.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "rt.plant.priority",
                "rt.plant.prefault_stack_kib",
                "rt.controller.core"
            ]
        );
        assert!(
            v[0].to_string().contains("= 200: must be 0 to 99"),
            "{}",
            v[0]
        );
        let run = RunSection {
            ticks: 0,
            namespace: "a/b".into(),
            ..RunSection::default()
        };
        let v = check(&run, "run");
        assert_eq!(v.len(), 2, "{v:?}");
    }
}

/// Only `[run]` and `[rt]` of a run config (any other table ignored): what a
/// service reads of a config whose machine-specific tables it cannot parse.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct RunAndRt {
    /// `[run]`.
    pub run: RunSection,
    /// `[rt]`.
    pub rt: RtSection,
}

impl Validate for RunAndRt {
    fn validate(&self, c: &mut Checker) {
        c.table("run", |t| self.run.validate(t));
        c.table("rt", |t| self.rt.validate(t));
    }
}
