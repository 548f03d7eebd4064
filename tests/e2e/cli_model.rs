//! `maglev model coefficients`: the derived Tables 5-8 through the real binary.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::time::Duration;

use maglev_e2e::run;
use serde_json::Value;

const T: Duration = Duration::from_secs(30);

fn coefficients() -> Value {
    let out = run("maglev", &["model", "coefficients", "--json"], T).unwrap();
    assert!(out.status.success(), "{}", out.stderr);
    serde_json::from_str(&out.stdout).unwrap()
}

fn arr(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// Within 0.05 % (4 significant digits) or half a unit of the last printed digit.
fn close(derived: f64, printed: &str) -> bool {
    let t: f64 = printed.parse().unwrap();
    let decimals = printed.split('.').nth(1).map_or(0, str::len) as i32;
    let tol = (0.5 * 10f64.powi(-decimals)).max(0.5 * 10f64.powf(t.abs().log10().floor() - 3.0));
    (derived - t).abs() <= tol * (1.0 + 1e-9)
}

#[test]
fn json_has_the_documented_shape_and_reproduces_the_tables() {
    let c = coefficients();
    let table5 = [
        "-0.2738", "0.4515", "-0.1647", "-0.0788", "-0.0136", "0.1452",
    ];
    let table7 = ["0.4999", "0.1699", "0.1647", "-0.0346", "0.0111", "0.1452"];
    let table6 = [
        [
            "-2.1692", "-0.95374", "-1.3177", "0.014524", "-0.35864", "1.1620",
        ],
        [
            "1.9106", "-1.4017", "-1.3177", "0.30333", "0.1919", "1.1620",
        ],
        [
            "0.25862", "2.3554", "-1.3177", "-0.31786", "0.16674", "1.1620",
        ],
    ];
    // Table 8, phase A K_Fy is garbled ("23239") in the source text: derived 2.3239.
    let table8 = [
        [
            "-0.46293",
            "2.3239",
            "1.3177",
            "-0.069721",
            "-0.14752",
            "1.1620",
        ],
        [
            "-1.7811", "-1.5629", "1.3177", "0.16262", "0.013379", "1.1620",
        ],
        [
            "2.244",
            "-0.76106",
            "1.3177",
            "-0.092894",
            "0.13414",
            "1.1620",
        ],
    ];
    let mut worst: f64 = 0.0;
    let mut check = |d: &[f64], t: &[&str]| {
        assert_eq!(d.len(), 6);
        for (x, p) in d.iter().zip(t) {
            assert!(close(*x, p), "derived {x} vs table {p}");
            let tv: f64 = p.parse().unwrap();
            worst = worst.max(((x - tv) / tv).abs());
        }
    };
    check(&arr(&c["strand"]["upper"]), &table5);
    check(&arr(&c["strand"]["lower"]), &table7);
    for (i, ph) in ["A", "B", "C"].iter().enumerate() {
        check(&arr(&c["phase"]["upper"][ph]), &table6[i]);
        check(&arr(&c["phase"]["lower"][ph]), &table8[i]);
    }
    eprintln!("largest relative deviation from the printed tables: {worst:.2e}");
}

#[test]
fn human_output_names_the_tables() {
    let out = run("maglev", &["model", "coefficients"], T).unwrap();
    assert!(out.status.success());
    for t in ["Table 5", "Table 6", "Table 7", "Table 8", "K_τz"] {
        assert!(out.stdout.contains(t), "missing {t} in:\n{}", out.stdout);
    }
}
