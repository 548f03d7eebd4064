//! The layers of ARCHITECTURE.md ("Layers and what may depend on what"), checked on
//! the crate graph `cargo tree` resolves for each crate alone: the contract and
//! the models build without any IPC crate, and no crate depends on a layer above
//! its own; and no source file is over 800 lines.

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
        "maglev-sim",
        &[
            "maglev-plant",
            "maglev-bridge",
            "zenoh",
            "maglev-report",
            "maglev-harness",
            "maglev",
        ],
    ),
    (
        "maglev-report",
        &[
            "maglev-plant",
            "maglev-bridge",
            "zenoh",
            "maglev-harness",
            "maglev",
        ],
    ),
    ("maglev-harness", &["maglev"]),
    (
        "maglev-logger",
        &["maglev-plant", "maglev-controller", "maglev"],
    ),
    (
        "maglev-controller",
        &["maglev-plant", "maglev-logger", "maglev-bridge", "maglev"],
    ),
    (
        "maglev-bridge",
        &["maglev-plant", "maglev-controller", "maglev"],
    ),
    (
        "maglev-c",
        &[
            "maglev-plant",
            "maglev-logger",
            "maglev-bridge",
            "maglev-sim",
            "maglev-harness",
            "zenoh",
            "maglev",
        ],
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

/// The top-level modules of the crate at `src` (files and folders) and, for each,
/// the other modules it names through `crate::` (comment lines left out).
fn module_graph(src: &std::path::Path) -> std::collections::BTreeMap<String, Vec<String>> {
    let mut files: Vec<(String, Vec<std::path::PathBuf>)> = Vec::new();
    for e in std::fs::read_dir(src).unwrap().flatten() {
        let p = e.path();
        let name = p.file_stem().unwrap().to_string_lossy().to_string();
        // A module is its file (`m.rs`) and its folder (`m/`, any depth) together.
        let mut paths: Vec<std::path::PathBuf> = Vec::new();
        if p.is_dir() {
            let mut stack = vec![p.clone()];
            while let Some(d) = stack.pop() {
                for f in std::fs::read_dir(&d).unwrap().flatten().map(|f| f.path()) {
                    if f.is_dir() {
                        stack.push(f);
                    } else if f.extension().is_some_and(|x| x == "rs") {
                        paths.push(f);
                    }
                }
            }
        } else if p.extension().is_some_and(|x| x == "rs") && name != "lib" && name != "main" {
            paths.push(p);
        }
        if paths.is_empty() {
            continue;
        }
        match files.iter_mut().find(|(n, _)| *n == name) {
            Some((_, v)) => v.extend(paths),
            None => files.push((name, paths)),
        }
    }
    let names: Vec<String> = files.iter().map(|(n, _)| n.clone()).collect();
    let mut graph = std::collections::BTreeMap::new();
    for (m, paths) in &files {
        let text: String = paths
            .iter()
            .flat_map(|p| {
                let t = std::fs::read_to_string(p).unwrap();
                t.lines()
                    .filter(|l| !l.trim_start().starts_with("//"))
                    .map(|l| format!("{l}\n"))
                    .collect::<Vec<_>>()
            })
            .collect();
        let mut to: Vec<String> = Vec::new();
        for (i, _) in text.match_indices("crate::") {
            let rest = &text[i + 7..];
            let idents: Vec<&str> = if let Some(group) = rest.strip_prefix('{') {
                let end = group.find('}').unwrap_or(group.len());
                group[..end]
                    .split(',')
                    .map(|x| x.trim().split("::").next().unwrap_or(""))
                    .collect()
            } else {
                let end = rest
                    .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
                    .unwrap_or(rest.len());
                vec![&rest[..end]]
            };
            for x in idents {
                if x != m && names.iter().any(|n| n == x) && !to.iter().any(|t| t == x) {
                    to.push(x.to_string());
                }
            }
        }
        to.sort();
        graph.insert(m.clone(), to);
    }
    graph
}

/// The modules of `graph` that reach themselves (lie on an import circle).
fn on_a_circle(graph: &std::collections::BTreeMap<String, Vec<String>>) -> Vec<String> {
    let reaches_itself = |start: &String| {
        let mut seen: Vec<&String> = Vec::new();
        let mut stack: Vec<&String> = graph[start].iter().collect();
        while let Some(v) = stack.pop() {
            if v == start {
                return true;
            }
            if !seen.contains(&v) {
                seen.push(v);
                stack.extend(graph.get(v).into_iter().flatten());
            }
        }
        false
    };
    graph
        .keys()
        .filter(|m| reaches_itself(m))
        .cloned()
        .collect()
}

/// The import circles between top-level modules that exist today, crate by crate:
/// a ratchet. A new circle fails the test; so does breaking one without taking it
/// off this list.
const KNOWN_CIRCLES: &[(&str, &[&str])] = &[
    ("crates/types/src", &[]),
    ("crates/model/src", &[]),
    ("crates/runtime/src", &[]),
    ("crates/sim/src", &[]),
    ("crates/report/src", &[]),
    ("services/plant/src", &[]),
    ("services/controller/src", &[]),
    ("services/logger/src", &[]),
    ("services/bridge/src", &[]),
    ("crates/harness/src", &[]),
    ("cli/maglev/src", &[]),
];

#[test]
fn no_import_circle_between_modules_beyond_the_known_ones() {
    for (src, known) in KNOWN_CIRCLES {
        let graph = module_graph(&repo_root().join(src));
        assert!(!graph.is_empty(), "{src}: no modules found");
        let circle = on_a_circle(&graph);
        assert_eq!(
            circle, *known,
            "{src}: modules on an import circle (the graph: {graph:?})"
        );
    }
}

/// The longest a source file may be, lines (tests included).
const MAX_FILE_LINES: usize = 800;

/// Every Rust and Python source file under version control is at most
/// [`MAX_FILE_LINES`] lines long (ARCHITECTURE.md lists none exempt today).
#[test]
fn no_source_file_is_longer_than_800_lines() {
    let out = Command::new("git")
        .current_dir(repo_root())
        .args(["ls-files", "*.rs", "*.py"])
        .output()
        .unwrap();
    assert!(out.status.success(), "git ls-files failed");
    let files = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(files.lines().count() > 50, "{files}");
    let long: Vec<String> = files
        .lines()
        .filter_map(|f| {
            let text = std::fs::read_to_string(repo_root().join(f)).ok()?;
            let n = text.lines().count();
            (n > MAX_FILE_LINES).then(|| format!("{f}: {n} lines"))
        })
        .collect();
    assert!(
        long.is_empty(),
        "files over {MAX_FILE_LINES} lines: {long:?}"
    );
}
