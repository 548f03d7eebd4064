//! The layers of ARCHITECTURE.md ("Layers and what may depend on what"), checked on
//! the crate graph `cargo tree` resolves for each crate alone: the contract and
//! the models build without any IPC crate, and no crate depends on a layer above
//! its own.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::process::Command;

use maglev_e2e::repo_root;

/// The packages (normal dependencies, features as that crate alone resolves them)
/// of `krate`.
fn deps(krate: &str) -> Vec<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(repo_root())
        .args([
            "tree",
            "--offline",
            "-e",
            "normal",
            "--prefix",
            "none",
            "-f",
            "{p}",
            "-p",
        ])
        .arg(krate)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect()
}

/// Each layer, and what its crates must never reach.
const RULES: &[(&str, &[&str])] = &[
    (
        "maglev-types",
        &[
            "iceoryx2",
            "maglev-validate",
            "maglev-runtime",
            "maglev-model",
        ],
    ),
    (
        "maglev-validate",
        &["iceoryx2", "maglev-runtime", "maglev-model"],
    ),
    (
        "maglev-model",
        &["iceoryx2", "zenoh", "maglev-runtime", "maglev-plant"],
    ),
    (
        "maglev-runtime",
        &[
            "maglev-model",
            "maglev-plant",
            "maglev-controller",
            "maglev",
        ],
    ),
    (
        "maglev-plant",
        &[
            "maglev-controller",
            "maglev-logger",
            "maglev-bridge",
            "maglev",
        ],
    ),
    (
        "maglev-logger",
        &["maglev-plant", "maglev-controller", "maglev"],
    ),
    (
        "maglev-controller",
        &["maglev-logger", "maglev-bridge", "maglev"],
    ),
    (
        "maglev-bridge",
        &["maglev-plant", "maglev-controller", "maglev"],
    ),
];

#[test]
fn no_crate_reaches_above_its_layer_and_the_models_have_no_ipc() {
    for (krate, forbidden) in RULES {
        let d = deps(krate);
        assert_eq!(d.first().map(String::as_str), Some(*krate), "{d:?}");
        for f in *forbidden {
            assert!(
                !d.iter().any(|p| p == f),
                "{krate} depends on {f}, a layer it must not reach: {d:?}"
            );
        }
    }
}
