//! The plant model interface: what the plant service, `maglev simulate`, replay
//! and soak need of a machine, so that one loop runs any machine.
//!
//! A model owns its state and its seeded random sources and is stepped one
//! control period at a time, in the same order everywhere (the tick kernel):
//!
//! ```text
//! frame = model.sense()               # sensors at k·T
//! (a controller answers frame; the model checks the answer)
//! model.apply(&cmd) | model.apply_safe_state()   # zero-order hold over [k·T, (k+1)·T)
//! model.advance()                     # integrate to (k+1)·T
//! truth = model.truth()               # → digest, excursions, truth stream
//! ```
//!
//! The cone machine ([`crate::Plant`]) is the first implementation; the passive
//! magnetic-bearing motor ([`crate::mb_motor`]) the second.

use core::fmt::Debug;

use maglev_types::{MAX_EXCURSIONS, Machine};
use maglev_validate::Validate;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::{ContactStats, ModelError};

/// A machine's sensor frame.
pub type Sensor<M> = <<M as PlantModel>::Machine as Machine>::Sensor;
/// A machine's command.
pub type Command<M> = <<M as PlantModel>::Machine as Machine>::Command;
/// A machine's ground truth.
pub type Truth<M> = <<M as PlantModel>::Machine as Machine>::Truth;

/// What a model found checking a controller's command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CommandCheck<C> {
    /// Every value finite and within the limits: apply as it is.
    Valid,
    /// A value is NaN or infinite: reject (handle like a missed command).
    NonFinite,
    /// Beyond the actuator's limit: apply this scaled-down command instead; the
    /// value is the command's largest magnitude (in the actuator's unit).
    Clamped(C, f64),
}

/// A model's configuration: the `[plant]` table of a run config.
pub trait ModelConfig:
    Clone + Debug + Default + Serialize + DeserializeOwned + Validate + Send + Sync + 'static
{
}

impl<T> ModelConfig for T where
    T: Clone + Debug + Default + Serialize + DeserializeOwned + Validate + Send + Sync + 'static
{
}

/// A plant model stepped one control period at a time. Nothing here may allocate,
/// lock or do I/O after [`PlantModel::new`]: the plant service calls every method
/// but `new` from its real-time loop.
pub trait PlantModel: Sized + Send + 'static {
    /// The machine: its wire types and excursions.
    type Machine: Machine;
    /// Its `[plant]` table.
    type Config: ModelConfig;

    /// The model at tick 0 in its configured initial state, all random sources
    /// seeded from `seed`.
    fn new(cfg: &Self::Config, seed: u64) -> Result<Self, ModelError>;
    /// Its configuration.
    fn config(&self) -> &Self::Config;
    /// Control period, s.
    fn period_s(&self) -> f64;
    /// Control periods integrated so far.
    fn tick(&self) -> u64;
    /// The sensor frame of the current tick (noise included).
    fn sense(&mut self) -> Sensor<Self>;
    /// Checks a controller's command against the actuators' limits.
    fn check(&self, cmd: &Command<Self>) -> CommandCheck<Command<Self>>;
    /// Holds `cmd` (already checked) over the next period; `false` if what the
    /// actuators would produce is not finite (the model then applies its safe state).
    fn apply(&mut self, cmd: &Command<Self>) -> bool;
    /// Applies the safe state (actuators off) over the next period.
    fn apply_safe_state(&mut self);
    /// Counts a tick on a held (stale) command.
    fn count_stale(&mut self);
    /// Ticks so far without a fresh valid command (held or safe state).
    fn stale_ticks(&self) -> u64;
    /// Integrates one control period.
    fn advance(&mut self);
    /// Ground truth at the current tick.
    fn truth(&self) -> Truth<Self>;
    /// The excursions of a truth sample, in the order of the machine's table
    /// (unused entries 0): what the limits judge, computed the same way by the
    /// plant service each tick and by the report from a recording.
    fn truth_excursions(truth: &Truth<Self>) -> [f64; MAX_EXCURSIONS];
    /// The limit of each excursion under `cfg` (unused entries +∞).
    fn limits_of(cfg: &Self::Config) -> [f64; MAX_EXCURSIONS];
    /// The limit of each excursion of this model.
    fn limits(&self) -> [f64; MAX_EXCURSIONS] {
        Self::limits_of(self.config())
    }
    /// Mechanical contacts (touchdowns) so far.
    fn contact(&self) -> ContactStats;
    /// Whether the rotor counts as levitated now (for re-levitation after a
    /// fault): its excursions within `within_m` of the centred pose, off any
    /// contact.
    fn levitated(&self, within_m: f64) -> bool;
}

/// The larger of two maxima, where NaN wins (`f64::max` would drop it): a maximum
/// over a trajectory that went non-finite is NaN, never a finite number.
#[inline]
pub fn worst(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.max(b)
    }
}

/// The largest excursions over a run, in the order of the machine's table; NaN
/// once the state went non-finite (NaN wins, see [`worst`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Maxima {
    /// The maxima (unused entries 0).
    pub values: [f64; MAX_EXCURSIONS],
}

impl Maxima {
    /// The excursions of `model` now.
    #[inline]
    pub fn of<M: PlantModel>(model: &M) -> Self {
        Self::of_truth::<M>(&model.truth())
    }

    /// The excursions of a truth sample of `M`.
    #[inline]
    pub fn of_truth<M: PlantModel>(truth: &Truth<M>) -> Self {
        Maxima {
            values: M::truth_excursions(truth),
        }
    }

    /// Takes the worse of each figure (NaN wins).
    #[inline]
    pub fn include(&mut self, other: Maxima) {
        for (a, b) in self.values.iter_mut().zip(other.values) {
            *a = worst(*a, b);
        }
    }

    /// Marks the run non-finite: every maximum NaN.
    pub fn poison(&mut self) {
        self.values = [f64::NAN; MAX_EXCURSIONS];
    }

    /// Every maximum within its limit (NaN compares false).
    #[inline]
    pub fn within(&self, limits: &[f64; MAX_EXCURSIONS]) -> bool {
        self.values.iter().zip(limits).all(|(v, l)| v <= l)
    }
}

/// The one stability verdict of every mode (`maglev simulate`, the plant service,
/// the run report): within the limits over the whole run, never non-finite, never
/// in mechanical contact.
pub fn stable(
    limits: &[f64; MAX_EXCURSIONS],
    maxima: &Maxima,
    non_finite: bool,
    touchdowns: u64,
) -> bool {
    maxima.within(limits) && !non_finite && touchdowns == 0
}

/// What arrived for the tick being answered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    /// Nothing (yet).
    None,
    /// Only a command with a non-finite value.
    Invalid,
    /// A valid command (possibly clamped).
    Valid,
}

impl Answer {
    /// The better of two answers (a valid command beats an invalid one beats none).
    #[inline]
    pub fn max_with(self, other: Answer) -> Answer {
        match (self, other) {
            (Answer::Valid, _) | (_, Answer::Valid) => Answer::Valid,
            (Answer::Invalid, _) | (_, Answer::Invalid) => Answer::Invalid,
            _ => Answer::None,
        }
    }
}

/// How a tick's answer is applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// Apply the newest valid command; `fresh` when it answered this tick (else it
    /// is held, and the tick counts as stale).
    Apply {
        /// It answered this tick.
        fresh: bool,
    },
    /// Apply the safe state: no valid command yet, or none for too long.
    SafeState,
}

/// The hold rule of every loop (the plant service in both modes, the in-process
/// kernel): a missing or invalid answer holds the newest valid command, and after
/// `safe_after` such ticks in a row the plant applies its safe state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Hold {
    /// Ticks in a row without a valid answer.
    pub stale_in_a_row: u64,
    /// `[run] safe_state_after_ticks`.
    pub safe_after: u64,
}

impl Hold {
    /// The rule with `[run] safe_state_after_ticks` = `safe_after`.
    pub fn new(safe_after: u64) -> Self {
        Hold {
            stale_in_a_row: 0,
            safe_after,
        }
    }

    /// Counts `answer` and decides, given whether a valid command was ever received.
    #[inline]
    pub fn decide(&mut self, answer: Answer, have_command: bool) -> Decision {
        if answer == Answer::Valid {
            self.stale_in_a_row = 0;
        } else {
            self.stale_in_a_row = self.stale_in_a_row.saturating_add(1);
        }
        if have_command && self.stale_in_a_row <= self.safe_after {
            Decision::Apply {
                fresh: answer == Answer::Valid,
            }
        } else {
            Decision::SafeState
        }
    }
}

/// The plant's half of the tick kernel in one process: the model's `check` of the
/// controller's answer (a non-finite command rejected, one beyond the actuators'
/// limit scaled down), then the [`Hold`] rule, then `apply` or `apply_safe_state`.
/// The plant service applies the same `check` and [`Hold`] to commands that come
/// over iceoryx2, so a controller gives one trajectory in process and across
/// processes in lockstep.
#[derive(Debug, Clone)]
pub struct Kernel<M: PlantModel> {
    hold: Hold,
    newest: Option<Command<M>>,
}

impl<M: PlantModel> Kernel<M> {
    /// The kernel with `[run] safe_state_after_ticks` = `safe_after`.
    pub fn new(safe_after: u64) -> Self {
        Kernel {
            hold: Hold::new(safe_after),
            newest: None,
        }
    }

    /// Checks `cmd` (the answer to the current frame) and applies what the rule
    /// says; returns what the model found.
    #[inline]
    pub fn apply_answer(&mut self, plant: &mut M, cmd: &Command<M>) -> CommandCheck<Command<M>> {
        let check = plant.check(cmd);
        let answer = match check {
            CommandCheck::Valid => {
                self.newest = Some(*cmd);
                Answer::Valid
            }
            CommandCheck::Clamped(c, _) => {
                self.newest = Some(c);
                Answer::Valid
            }
            CommandCheck::NonFinite => Answer::Invalid,
        };
        match (self.hold.decide(answer, self.newest.is_some()), self.newest) {
            (Decision::Apply { fresh }, Some(c)) => {
                // A non-finite actuation makes the model apply its safe state itself.
                let _ = plant.apply(&c);
                if !fresh {
                    plant.count_stale();
                }
            }
            _ => plant.apply_safe_state(),
        }
        check
    }
}
