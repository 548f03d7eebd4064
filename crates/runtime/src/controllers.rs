//! The controllers of a run (`[[controllers]]`): each with a name, a program and
//! a role. One is `active` (its commands are applied), the others `shadow` (they
//! get every frame and answer; their commands are compared, never applied) or
//! `fallback` (a shadow whose answer the plant applies in the same tick when the
//! active one has none). Each publishes on the command stream of its name
//! ([`maglev_types::command_service_name`]); a controller learns its name from
//! [`CONTROLLER_NAME_ENV`].

use serde::{Deserialize, Serialize};

use crate::validate::{Checker, Validate};
use maglev_types::{MAIN_CONTROLLER, MAX_CONTROLLERS, controller_name_problem};

/// The environment variable that tells a controller its name (default
/// [`MAIN_CONTROLLER`]).
pub const CONTROLLER_NAME_ENV: &str = "MAGLEV_CONTROLLER_NAME";

/// `program` of the built-in controller (`maglev controller`).
pub const BUILTIN: &str = "builtin";

/// What a controller's commands do in the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Role {
    /// Its commands are applied.
    #[default]
    Active,
    /// It answers every frame; its commands are recorded and compared with the
    /// applied ones, never applied.
    Shadow,
    /// A shadow whose answer is applied, in the same tick, when the active
    /// controller has none (missed, invalid, or gone): at most one per run.
    Fallback,
}

impl Role {
    /// Its name in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Active => "active",
            Role::Shadow => "shadow",
            Role::Fallback => "fallback",
        }
    }
}

/// `[run] fallback_policy`: what the plant does once the fallback's answer has
/// been applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum FallbackPolicy {
    /// The active controller's answers are applied again as soon as it answers
    /// in time again.
    #[default]
    Return,
    /// The fallback stays applied for the rest of the run.
    Switch,
}

/// One `[[controllers]]` entry.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerEntry {
    /// Its name: 1 to 24 characters of a-z, 0-9, `-`, `_`; unique in the run.
    /// `main` publishes on `maglev/<ns>/command`, any other on
    /// `maglev/<ns>/command/<name>`.
    pub name: String,
    /// `builtin` (the built-in controller of the machine) or a shell command
    /// (`exec`ed, like `--controller-cmd`). Default `builtin`.
    #[serde(default = "builtin")]
    pub program: String,
    /// `active`, `shadow` or `fallback`. Default `active`.
    #[serde(default)]
    pub role: Role,
    /// The tick at which this shadow or fallback becomes the active controller,
    /// at the tick boundary (the active one takes its role), ticks from 1.
    /// Default: never.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub switch_at_tick: Option<u64>,
}

fn builtin() -> String {
    BUILTIN.to_string()
}

impl ControllerEntry {
    /// The entry `name` running `program` (`builtin` or a command) as `role`.
    pub fn new(name: &str, program: &str, role: Role) -> Self {
        ControllerEntry {
            name: name.to_string(),
            program: program.to_string(),
            role,
            switch_at_tick: None,
        }
    }

    /// The shell command of a program of the user's; `None` for the built-in.
    pub fn command(&self) -> Option<&str> {
        (self.program != BUILTIN).then_some(self.program.as_str())
    }
}

/// The run's controllers, resolved: never empty (a run that names none has the
/// built-in as `main`, active).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Controllers(pub Vec<ControllerEntry>);

impl Default for Controllers {
    fn default() -> Self {
        Controllers(vec![ControllerEntry::new(
            MAIN_CONTROLLER,
            BUILTIN,
            Role::Active,
        )])
    }
}

impl Controllers {
    /// The entries in order.
    pub fn iter(&self) -> std::slice::Iter<'_, ControllerEntry> {
        self.0.iter()
    }

    /// The active entry's index (the first, if the list has none: refused by
    /// [`Controllers::problems`]).
    pub fn active(&self) -> usize {
        self.0
            .iter()
            .position(|c| c.role == Role::Active)
            .unwrap_or(0)
    }

    /// The entry `name`.
    pub fn get(&self, name: &str) -> Option<&ControllerEntry> {
        self.0.iter().find(|c| c.name == name)
    }

    /// Every problem of the list, each naming the entry: no entry or more than
    /// [`MAX_CONTROLLERS`], a bad or repeated name, not exactly one active, more
    /// than one fallback.
    pub fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        let n = self.0.len();
        if n == 0 || n > MAX_CONTROLLERS {
            out.push(format!(
                "a run has 1 to {MAX_CONTROLLERS} controllers, this one {n}"
            ));
        }
        for (i, c) in self.0.iter().enumerate() {
            if let Some(p) = controller_name_problem(&c.name) {
                out.push(p);
            }
            if self.0[..i].iter().any(|o| o.name == c.name) {
                out.push(format!("two controllers are named `{}`", c.name));
            }
            match (c.role, c.switch_at_tick) {
                (Role::Active, Some(_)) => out.push(format!(
                    "controller `{}` is the active one: `switch_at_tick` is for a shadow or the fallback",
                    c.name
                )),
                (_, Some(0)) => out.push(format!(
                    "controller `{}`: `switch_at_tick` counts from 1 (tick 0 has no answer to take over)",
                    c.name
                )),
                (_, Some(t)) if self.0[..i].iter().any(|o| o.switch_at_tick == Some(t)) => {
                    out.push(format!("two controllers switch at tick {t}"));
                }
                _ => {}
            }
            if c.program.trim().is_empty() {
                out.push(format!(
                    "controller `{}` has an empty program (`builtin` or a command)",
                    c.name
                ));
            }
        }
        let named = |r: Role| -> Vec<&str> {
            self.0
                .iter()
                .filter(|c| c.role == r)
                .map(|c| c.name.as_str())
                .collect()
        };
        match named(Role::Active).as_slice() {
            [_] => {}
            [] if n > 0 => out.push("no controller has the role `active`".into()),
            [] => {}
            more => out.push(format!(
                "exactly one controller is `active`; these are: {}",
                more.join(", ")
            )),
        }
        let fallbacks = named(Role::Fallback);
        if fallbacks.len() > 1 {
            out.push(format!(
                "at most one controller is the `fallback`; these are: {}",
                fallbacks.join(", ")
            ));
        }
        out
    }
}

impl Controllers {
    /// The switches the run plans: (tick, index in the list), in tick order.
    pub fn switches(&self) -> Vec<(u64, usize)> {
        let mut v: Vec<(u64, usize)> = self
            .0
            .iter()
            .enumerate()
            .filter_map(|(i, c)| c.switch_at_tick.map(|t| (t, i)))
            .collect();
        v.sort_unstable();
        v
    }
}

impl Validate for Controllers {
    fn validate(&self, c: &mut Checker) {
        for p in self.problems() {
            c.require(
                false,
                "controllers",
                format!("{} entries", self.0.len()),
                &p,
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn list(entries: &[(&str, Role)]) -> Controllers {
        Controllers(
            entries
                .iter()
                .map(|(n, r)| ControllerEntry::new(n, BUILTIN, *r))
                .collect(),
        )
    }

    #[test]
    fn the_default_is_the_builtin_main_active_and_valid() {
        let d = Controllers::default();
        assert_eq!(d.0.len(), 1);
        assert_eq!(d.0[0].name, MAIN_CONTROLLER);
        assert_eq!(d.0[0].command(), None);
        assert!(d.problems().is_empty());
    }

    #[test]
    fn two_actives_a_second_fallback_and_bad_names_are_each_named() {
        let p = list(&[
            ("main", Role::Active),
            ("lqr", Role::Active),
            ("a", Role::Fallback),
            ("b", Role::Fallback),
        ])
        .problems();
        assert!(p.iter().any(|m| m.contains("main, lqr")), "{p:?}");
        assert!(p.iter().any(|m| m.contains("a, b")), "{p:?}");
        let p = list(&[("main", Role::Active), ("main", Role::Shadow)]).problems();
        assert!(
            p.iter()
                .any(|m| m.contains("two controllers are named `main`"))
        );
        let p = list(&[("Main", Role::Active)]).problems();
        assert!(p.iter().any(|m| m.contains("a-z")), "{p:?}");
        let p = list(&[("x", Role::Shadow)]).problems();
        assert!(p.iter().any(|m| m.contains("no controller has the role")));
        let five: Vec<(&str, Role)> = ["a", "b", "c", "d", "e"]
            .iter()
            .map(|n| (*n, Role::Shadow))
            .collect();
        assert!(list(&five).problems()[0].contains("1 to 4 controllers"));
    }
}
