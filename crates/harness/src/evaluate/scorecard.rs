//! The scorecard: every case's figures for every controller side by side, the
//! better figure marked, pass or fail per case, and what the suite cost
//! (`scorecard.md`, `scorecard.json`).

use std::fmt::Write as _;

use serde::Serialize;

use super::case::CaseRecord;
use super::figures::FIGURES;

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
    /// Cases run at once.
    pub jobs: usize,
    /// Wall time of the whole suite, s.
    pub wall_s: f64,
    /// CPU time of every case together, s.
    pub cpu_s: f64,
}

impl Scorecard {
    /// Builds the scorecard of `records` (any order).
    pub fn new(
        suite: (&str, &str),
        controllers: Vec<String>,
        cases: Vec<String>,
        mut records: Vec<CaseRecord>,
        jobs: usize,
        wall_s: f64,
    ) -> Self {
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
                        if is_best(&row, f.key, r) {
                            best[k] += 1;
                        }
                    }
                }
            }
        }
        let cpu_s = records.iter().map(|r| r.cpu_s).sum();
        Scorecard {
            suite: suite.0.to_string(),
            suite_path: suite.1.to_string(),
            controllers,
            cases,
            records,
            passed,
            best,
            jobs,
            wall_s,
            cpu_s,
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
            "{} cases × {} controllers in {:.1} s wall on {} worker{} ({:.1} s CPU); {}.\n",
            self.cases.len(),
            self.controllers.len(),
            self.wall_s,
            self.jobs,
            if self.jobs == 1 { "" } else { "s" },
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
        m += "\nLower is better for every figure; ✓ marks the best of a row. A case passes when it ran to its end with the rotor within the plant's limits.\n";
        for case in &self.cases {
            let row: Vec<&CaseRecord> = self.records.iter().filter(|r| &r.case == case).collect();
            m += &case_table(case, &row);
        }
        m
    }

    /// The console summary: one line per case and controller.
    pub fn summary(&self, dir: &str) -> String {
        let mut s = String::new();
        for r in &self.records {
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
            "{} runs in {:.1} s wall on {} worker{} ({:.1} s CPU); scorecard.md, scorecard.json in {dir}",
            self.records.len(),
            self.wall_s,
            self.jobs,
            if self.jobs == 1 { "" } else { "s" },
            self.cpu_s
        );
        s
    }
}

/// `r` has the lowest value of figure `key` in `row` (ties included); a figure not
/// reached is worse than any value, and none is best when nobody has it.
fn is_best(row: &[&CaseRecord], key: &str, r: &CaseRecord) -> bool {
    let v = |r: &CaseRecord| r.figures.get(key).copied().flatten();
    let Some(mine) = v(r) else {
        return false;
    };
    row.iter().filter_map(|o| v(o)).all(|o| mine <= o)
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
            let mark = if row.len() > 1 && is_best(row, f.key, r) {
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
            replay: String::new(),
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
            1,
            2.0,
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
}
