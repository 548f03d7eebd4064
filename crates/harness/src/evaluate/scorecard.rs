//! The scorecard: every case's figures for every controller side by side, the
//! better figure marked, pass or fail per case, and what the suite cost
//! (`scorecard.md`, `scorecard.json`).

use std::fmt::Write as _;

use serde::Serialize;

use super::case::{CaseRecord, Trace};
use super::figures::{Better, FIGURES, FigureKind};

/// The worst case of one figure in a sweep, for one controller.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Worst {
    /// The figure's key.
    pub figure: String,
    /// Its worst (largest) value, SI; `null`: not reached in some case.
    pub value: Option<f64>,
    /// The case it came from.
    pub case: String,
    /// The command that runs that case again.
    pub replay: String,
}

/// One controller's results over a sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepResult {
    /// The controller.
    pub controller: String,
    /// Its cases in the sweep.
    pub cases: usize,
    /// Those that passed.
    pub passed: usize,
    /// passed / cases, %.
    pub pass_rate_pct: f64,
    /// The worst case of each figure.
    pub worst: Vec<Worst>,
}

/// A sweep's summary (`scorecard.json` `sweeps[]`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepSummary {
    /// The sweep's name.
    pub name: String,
    /// The swept keys.
    pub keys: Vec<String>,
    /// Per controller.
    pub results: Vec<SweepResult>,
}

/// `scorecard.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scorecard {
    /// The suite's name.
    pub suite: String,
    /// Its file.
    pub suite_path: String,
    /// The controllers, the one under test first (the exit status is its).
    pub controllers: Vec<String>,
    /// The case ids, in suite order.
    pub cases: Vec<String>,
    /// One record per case and controller, case-major.
    pub records: Vec<CaseRecord>,
    /// Per controller: its cases that passed (ran to the end within the limits).
    pub passed: Vec<usize>,
    /// Per controller: the figures where it was best or tied (with at least two
    /// controllers).
    pub best: Vec<usize>,
    /// Cases run at once (on Ray: the cluster's CPUs over the CPUs per case).
    pub jobs: usize,
    /// Where the cases ran: `this machine`, or the Ray cluster and its size.
    pub runner: String,
    /// Wall time of the whole suite, s.
    pub wall_s: f64,
    /// CPU time of every case together, s.
    pub cpu_s: f64,
    /// Per sweep: the pass rate and the worst case of each figure, per controller.
    pub sweeps: Vec<SweepSummary>,
    /// The traces of the cases outside sweeps, for the plots: (case, controller,
    /// trace).
    #[serde(skip)]
    pub traces: Vec<(String, String, Trace)>,
}

impl Scorecard {
    /// Builds the scorecard of `records` (any order).
    pub fn new(
        suite: (&str, &str),
        controllers: Vec<String>,
        cases: Vec<String>,
        mut records: Vec<CaseRecord>,
        (jobs, runner): (usize, String),
        wall_s: f64,
        sweeps: &[(String, Vec<String>)],
    ) -> Self {
        let traces = records
            .iter_mut()
            .filter_map(|r| Some((r.case.clone(), r.controller.clone(), r.trace.take()?)))
            .collect();
        let pos = |r: &CaseRecord| {
            let c = cases
                .iter()
                .position(|c| *c == r.case)
                .unwrap_or(usize::MAX);
            let k = controllers
                .iter()
                .position(|k| *k == r.controller)
                .unwrap_or(usize::MAX);
            (c, k)
        };
        records.sort_by_key(pos);
        let passed = controllers
            .iter()
            .map(|k| {
                records
                    .iter()
                    .filter(|r| &r.controller == k && r.passed())
                    .count()
            })
            .collect();
        let mut best = vec![0; controllers.len()];
        if controllers.len() > 1 {
            for case in &cases {
                let row: Vec<&CaseRecord> = records.iter().filter(|r| &r.case == case).collect();
                for f in FIGURES {
                    for (k, r) in row.iter().enumerate() {
                        if is_best(&row, &f, r) {
                            best[k] += 1;
                        }
                    }
                }
            }
        }
        let cpu_s = records.iter().map(|r| r.cpu_s).sum();
        let sweeps = sweeps
            .iter()
            .map(|(name, keys)| sweep_summary(name, keys, &controllers, &records))
            .collect();
        Scorecard {
            suite: suite.0.to_string(),
            suite_path: suite.1.to_string(),
            controllers,
            cases,
            records,
            passed,
            best,
            jobs,
            runner,
            wall_s,
            cpu_s,
            sweeps,
            traces,
        }
    }

    /// Every case of the controller under test passed.
    pub fn passed(&self) -> bool {
        self.passed.first().copied() == Some(self.cases.len())
    }

    /// `scorecard.md`.
    pub fn markdown(&self) -> String {
        let mut m = format!("# Scorecard: suite {}\n\n", self.suite);
        let _ = writeln!(
            m,
            "{} cases × {} controllers in {:.1} s wall on {} worker{} of {} ({:.1} s CPU); {}.\n",
            self.cases.len(),
            self.controllers.len(),
            self.wall_s,
            self.jobs,
            if self.jobs == 1 { "" } else { "s" },
            self.runner,
            self.cpu_s,
            self.suite_path
        );
        m += "| controller | cases passed | best figures |\n| --- | --- | --- |\n";
        for (k, c) in self.controllers.iter().enumerate() {
            let _ = writeln!(
                m,
                "| `{c}` | {} of {} | {} |",
                self.passed[k],
                self.cases.len(),
                if self.controllers.len() > 1 {
                    self.best[k].to_string()
                } else {
                    "-".into()
                }
            );
        }
        m += "\nLower is better for every figure but the damping ratio (higher is better) and the natural frequency and critical speed (properties, not marked); ✓ marks the best of a row. A case passes when it ran to its end with the rotor within the plant's limits.\n";
        for case in &self.cases {
            let row: Vec<&CaseRecord> = self.records.iter().filter(|r| &r.case == case).collect();
            if row.iter().any(|r| r.sweep.is_none()) {
                m += &case_table(case, &row);
            }
        }
        for sw in &self.sweeps {
            m += &sweep_table(sw);
        }
        m
    }

    /// The console summary: one line per case and controller.
    pub fn summary(&self, dir: &str) -> String {
        let mut s = String::new();
        for r in self
            .records
            .iter()
            .filter(|r| r.sweep.is_none() || !r.passed())
        {
            let verdict = match (&r.error, r.within_limits) {
                (Some(_), _) => "ERROR",
                (None, Some(true)) => "pass",
                _ => "FAIL",
            };
            let _ = writeln!(
                s,
                "{:<30} {:<24} {verdict:<5} {}",
                r.case,
                truncate(&r.controller, 24),
                r.error
                    .as_deref()
                    .map_or_else(|| short_figures(r), first_line)
            );
        }
        for sw in &self.sweeps {
            for r in &sw.results {
                let _ = writeln!(
                    s,
                    "sweep {} ({}): {} {} of {} passed ({:.1} %)",
                    sw.name,
                    sw.keys.join(", "),
                    truncate(&r.controller, 24),
                    r.passed,
                    r.cases,
                    r.pass_rate_pct
                );
            }
        }
        for (k, c) in self.controllers.iter().enumerate() {
            let _ = writeln!(
                s,
                "{}: {} of {} cases passed{}",
                c,
                self.passed[k],
                self.cases.len(),
                if self.controllers.len() > 1 {
                    format!(", best in {} figures", self.best[k])
                } else {
                    String::new()
                }
            );
        }
        let _ = writeln!(
            s,
            "{} runs in {:.1} s wall on {} worker{} of {} ({:.1} s CPU); scorecard.md, scorecard.json in {dir}",
            self.records.len(),
            self.wall_s,
            self.jobs,
            if self.jobs == 1 { "" } else { "s" },
            self.runner,
            self.cpu_s
        );
        s
    }
}

fn sweep_summary(
    name: &str,
    keys: &[String],
    controllers: &[String],
    records: &[CaseRecord],
) -> SweepSummary {
    let results = controllers
        .iter()
        .map(|c| {
            let mine: Vec<&CaseRecord> = records
                .iter()
                .filter(|r| &r.controller == c && r.sweep.as_deref() == Some(name))
                .collect();
            let passed = mine.iter().filter(|r| r.passed()).count();
            let worst = FIGURES.iter().filter_map(|f| worst_of(&mine, f)).collect();
            SweepResult {
                controller: c.clone(),
                cases: mine.len(),
                passed,
                pass_rate_pct: 100.0 * passed as f64 / mine.len().max(1) as f64,
                worst,
            }
        })
        .collect();
    SweepSummary {
        name: name.to_string(),
        keys: keys.to_vec(),
        results,
    }
}

/// The case with the worst value of `f`: the largest, or the smallest where
/// higher is better (a value not reached is the worst); none for a figure that
/// is neither.
fn worst_of(records: &[&CaseRecord], f: &FigureKind) -> Option<Worst> {
    let sign = match f.better {
        Better::Lower => 1.0,
        Better::Higher => -1.0,
        Better::Neither => return None,
    };
    let rank = |v: Option<f64>| v.map_or(f64::INFINITY, |v| sign * v);
    let (r, v) = records
        .iter()
        .filter_map(|r| Some((*r, *r.figures.get(f.key)?)))
        .max_by(|a, b| rank(a.1).total_cmp(&rank(b.1)))?;
    Some(Worst {
        figure: f.key.to_string(),
        value: v,
        case: r.case.clone(),
        replay: r.replay.clone(),
    })
}

fn sweep_table(sw: &SweepSummary) -> String {
    let mut m = format!(
        "\n## sweep {} (over {})\n\n| controller | passed | figure | worst | in case |\n| --- | --- | --- | --- | --- |\n",
        sw.name,
        sw.keys.join(", ")
    );
    for r in &sw.results {
        let rate = format!("{} of {} ({:.1} %)", r.passed, r.cases, r.pass_rate_pct);
        if r.worst.is_empty() {
            let _ = writeln!(
                m,
                "| `{}` | {rate} | - | - | - |",
                truncate(&r.controller, 40)
            );
        }
        for (i, w) in r.worst.iter().enumerate() {
            let kind = FIGURES.iter().find(|f| f.key == w.figure);
            let (label, unit, scale) =
                kind.map_or((w.figure.as_str(), "", 1.0), |f| (f.label, f.unit, f.scale));
            let value = w.value.map_or("not reached".to_string(), |v| {
                format!("{:.4} {unit}", v * scale)
            });
            let (who, pass) = if i == 0 {
                (format!("`{}`", truncate(&r.controller, 40)), rate.clone())
            } else {
                (String::new(), String::new())
            };
            let _ = writeln!(m, "| {who} | {pass} | {label} | {value} | `{}` |", w.case);
        }
    }
    m += "\nRun a worst case again alone with its `--case` (scorecard.json `sweeps[].results[].worst[].replay`).\n";
    m
}

/// `r` has the best value of figure `f` in `row` (ties included: the lowest, or
/// the highest for a figure where higher is better); a figure not reached is
/// worse than any value, and a figure that is neither better high nor low is
/// never marked.
fn is_best(row: &[&CaseRecord], f: &FigureKind, r: &CaseRecord) -> bool {
    let v = |r: &CaseRecord| r.figures.get(f.key).copied().flatten();
    let Some(mine) = v(r) else {
        return false;
    };
    match f.better {
        Better::Lower => row.iter().filter_map(|o| v(o)).all(|o| mine <= o),
        Better::Higher => row.iter().filter_map(|o| v(o)).all(|o| mine >= o),
        Better::Neither => false,
    }
}

fn case_table(case: &str, row: &[&CaseRecord]) -> String {
    let mut m = format!("\n## {case}\n\n| figure |");
    for r in row {
        let _ = write!(m, " `{}` |", truncate(&r.controller, 40));
    }
    m += "\n| --- |";
    m += &" --- |".repeat(row.len());
    m += "\n";
    for f in FIGURES {
        if !row.iter().any(|r| r.figures.contains_key(f.key)) {
            continue;
        }
        let _ = write!(m, "| {}, {} |", f.label, f.unit);
        for r in row {
            let cell = match r.figures.get(f.key) {
                None => "-".to_string(),
                Some(None) => "not reached".to_string(),
                Some(Some(v)) => format!("{:.4}", v * f.scale),
            };
            let mark = if row.len() > 1 && is_best(row, &f, r) {
                " ✓"
            } else {
                ""
            };
            let _ = write!(m, " {cell}{mark} |");
        }
        m += "\n";
    }
    m += "| verdict |";
    for r in row {
        let v = match (&r.error, r.within_limits) {
            (Some(e), _) => format!("ERROR: {}", first_line(e)),
            (None, Some(true)) => "pass".into(),
            (None, _) => "FAIL: beyond a limit".into(),
        };
        let _ = write!(m, " {v} |");
    }
    m += "\n| digest |";
    for r in row {
        let d = r.digest.as_deref().map_or("-", |d| &d[..d.len().min(16)]);
        let _ = write!(m, " `{d}` |");
    }
    m += "\n| wall / CPU, s |";
    for r in row {
        let _ = write!(m, " {:.2} / {:.2} |", r.wall_s, r.cpu_s);
    }
    m += "\n\nRun again alone:\n\n";
    for r in row {
        let _ = writeln!(m, "    {}", r.replay);
    }
    m
}

/// The first three figures the case has, for the console.
fn short_figures(r: &CaseRecord) -> String {
    FIGURES
        .iter()
        .filter_map(|f| {
            let v = r.figures.get(f.key)?;
            Some(match v {
                Some(v) => format!("{} {:.3} {}", f.label, v * f.scale, f.unit),
                None => format!("{} not reached", f.label),
            })
        })
        .take(3)
        .collect::<Vec<_>>()
        .join("; ")
}

fn first_line(text: &str) -> String {
    truncate(text.lines().next().unwrap_or(""), 160)
}

fn truncate(text: &str, n: usize) -> String {
    if text.chars().count() <= n {
        text.to_string()
    } else {
        let mut t: String = text.chars().take(n.saturating_sub(1)).collect();
        t.push('…');
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    fn record(case: &str, controller: &str, overshoot: Option<f64>, ok: bool) -> CaseRecord {
        let mut figures = BTreeMap::new();
        figures.insert("overshoot_pct".to_string(), overshoot);
        CaseRecord {
            case: case.into(),
            controller: controller.into(),
            scenario: case.into(),
            variant: None,
            seed: 1,
            ticks: 10,
            digest: Some("ab".into()),
            within_limits: Some(ok),
            figures,
            wall_s: 1.0,
            cpu_s: 0.5,
            error: None,
            replay: format!("maglev evaluate --case {case}"),
            sweep: None,
            params: BTreeMap::new(),
            trace: None,
        }
    }

    #[test]
    fn the_lower_figure_is_marked_and_a_missing_one_is_never_best() {
        let rows = vec![
            record("a", "mine", Some(20.0), true),
            record("a", "builtin", Some(31.4), true),
            record("b", "mine", None, false),
            record("b", "builtin", Some(5.0), true),
        ];
        let s = Scorecard::new(
            ("s", "s.toml"),
            vec!["mine".into(), "builtin".into()],
            vec!["a".into(), "b".into()],
            rows,
            (1, "this machine".into()),
            2.0,
            &[],
        );
        assert_eq!(s.best, vec![1, 1]);
        assert_eq!(s.passed, vec![1, 2]);
        assert!(!s.passed(), "the controller under test failed case b");
        let md = s.markdown();
        assert!(
            md.contains("| overshoot (first reference step), % | 20.0000 ✓ | 31.4000 |"),
            "{md}"
        );
        assert!(
            md.contains("| not reached | 5.0000 ✓ |") || md.contains(" not reached | 5.0000 ✓ |"),
            "{md}"
        );
        assert!(md.contains("FAIL: beyond a limit"), "{md}");
    }

    #[test]
    fn a_sweep_reports_its_pass_rate_and_the_worst_case_of_each_figure() {
        let mut rows = Vec::new();
        for (i, v) in [Some(3.0), Some(9.0), None, Some(1.0)]
            .into_iter()
            .enumerate()
        {
            let mut r = record(&format!("s/000{i}"), "mine", v, i != 1);
            r.sweep = Some("s".into());
            if i == 3 {
                r.error = Some("the controller process exited".into());
                r.figures.clear();
            }
            rows.push(r);
        }
        let cases = (0..4).map(|i| format!("s/000{i}")).collect();
        let s = Scorecard::new(
            ("s", "s.toml"),
            vec!["mine".into()],
            cases,
            rows,
            (1, "this machine".into()),
            1.0,
            &[("s".into(), vec!["seed".into()])],
        );
        let r = &s.sweeps[0].results[0];
        assert_eq!((r.cases, r.passed), (4, 2), "one beyond a limit, one error");
        assert!((r.pass_rate_pct - 50.0).abs() < 1e-9);
        let w = &r.worst[0];
        assert_eq!(
            (w.figure.as_str(), w.value, w.case.as_str()),
            ("overshoot_pct", None, "s/0002")
        );
        assert!(
            s.markdown()
                .contains("| overshoot (first reference step) | not reached | `s/0002` |"),
            "{}",
            s.markdown()
        );
    }
}
