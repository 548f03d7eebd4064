//! The conformance suite: one set of tests run for every machine of the build
//! (`MachineKind::ALL`, the contract's one list). A new machine is checked by it
//! as soon as it is registered, with nothing added here:
//! - the tick kernel's `check`: an over-limit command is scaled down to one the
//!   model accepts, a non-finite one is rejected;
//! - three processes in lockstep give the in-process loop's digest, the report
//!   judges the machine's own excursions, and the recording replays bit-exact
//!   through the built-in controller in process and as a process;
//! - a built-in controller of another machine is refused, naming both machines.
//!
//! The processes run one at a time (a lock), each in its own namespace and output
//! folder, with hard timeouts. Nothing here asserts on timing.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Duration;

use maglev_e2e::{bin_dir, run, scratch_dir};
use maglev_model::model::CommandCheck;
use maglev_model::{PlantModel, registry::MachineKind};
use maglev_sim::machines::MachineRun;
use maglev_types::{Described, Machine, Scalar};
use serde_json::Value;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Lockstep ticks of each run (0.3 s at 10 kHz).
const TICKS: u64 = 3000;

/// A run config of `kind` alone: its model's and built-in controller's defaults.
fn config_of(kind: MachineKind, dir: &Path) -> PathBuf {
    let path = dir.join(format!("{}.toml", kind.name()));
    std::fs::write(&path, format!("machine = \"{}\"\n", kind.name())).unwrap();
    path
}

/// `cmd` with every floating-point field set to `v` (through its CDR encoding,
/// whose body has the field table's offsets).
fn with_floats<C: Described>(cmd: &C, v: f64) -> C {
    let mut buf = Vec::new();
    cmd.write_cdr(&mut buf);
    let header = buf.len() - maglev_types::cdr::body_len(&C::DESC);
    for f in C::DESC.fields.iter().filter(|f| f.kind == Scalar::F64) {
        for i in 0..f.len {
            let at = header + f.offset + i * 8;
            buf[at..at + 8].copy_from_slice(&v.to_le_bytes());
        }
    }
    C::read_cdr(&buf).unwrap()
}

fn kernel_check_of<R: MachineRun>() {
    let mut plant = R::Model::new(&Default::default(), 1).unwrap();
    let mut controller = R::builtin(&Default::default()).unwrap();
    let frame = plant.sense();
    let cmd = maglev_controller::Controller::step(&mut controller, &frame);
    let name = <R as Machine>::DESC.name;
    assert!(
        matches!(plant.check(&cmd), CommandCheck::Valid),
        "{name}: the built-in controller's first command is within the limits"
    );
    match plant.check(&with_floats(&cmd, 1e9)) {
        CommandCheck::Clamped(scaled, magnitude) => {
            assert!(magnitude >= 1e9, "{name}: {magnitude}");
            assert!(scaled.all_finite(), "{name}");
            assert!(
                matches!(plant.check(&scaled), CommandCheck::Valid),
                "{name}: the scaled command is one the model accepts"
            );
        }
        _ => panic!("{name}: an over-limit command is scaled down"),
    }
    assert!(
        matches!(
            plant.check(&with_floats(&cmd, f64::NAN)),
            CommandCheck::NonFinite
        ),
        "{name}: a NaN command is rejected"
    );
}

#[test]
fn every_machine_kernel_scales_an_over_limit_command_and_rejects_a_non_finite_one() {
    for kind in MachineKind::ALL {
        maglev_sim::with_run!(kind, R => kernel_check_of::<R>());
    }
}

/// The digest of `ticks` ticks of the run config in `dir`, in this process.
fn in_process_digest(dir: &str, ticks: u64) -> String {
    let cfg = maglev_sim::run::read_config(Path::new(dir)).unwrap();
    let mut reference = cfg.digest_reference().unwrap();
    reference.advance_to(ticks);
    assert_eq!(reference.ticks(), ticks);
    reference.digest()
}

fn lockstep_digest_and_replay(kind: MachineKind, cfg: &Path) {
    let name = kind.name();
    let ticks = TICKS.to_string();
    let cfg = cfg.to_string_lossy();
    let args = ["--config", &*cfg, "--mode", "lockstep", "--ticks", &ticks];
    let (r, code) = maglev_e2e::maglev_run(&format!("conf-{name}"), &args).unwrap();
    assert_eq!(code, 0, "{name}: {}", maglev_e2e::run_logs(&r));
    assert_eq!(r["stable"], true, "{name}: {r:#}");
    assert_eq!(r["model"], name);
    let names: Vec<&str> = r["excursions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["name"].as_str().unwrap())
        .collect();
    let want: Vec<&str> = kind.desc().excursions.iter().map(|e| e.name).collect();
    assert_eq!(
        names, want,
        "{name}: the report judges the machine's excursions"
    );
    for e in &want {
        assert!(r["limits"][*e].as_f64().is_some(), "{name}: limit of {e}");
        assert!(r[*e].as_f64().is_some(), "{name}: maximum of {e}");
    }
    let dir = r["run_dir"].as_str().unwrap();
    let plant: Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{dir}/plant.json")).unwrap())
            .unwrap();
    assert_eq!(plant["ticks"], TICKS, "{name}");
    let digest = plant["extra"]["digest"].as_str().unwrap();
    assert_eq!(in_process_digest(dir, TICKS), digest, "{name}: one digest");
    for extra in [&[][..], &["--process"][..]] {
        let mut args = vec!["replay", dir, "--json"];
        args.extend_from_slice(extra);
        let out = run("maglev", &args, Duration::from_secs(120)).unwrap();
        assert_eq!(
            out.status.code(),
            Some(0),
            "{name} {extra:?}: {}{}",
            out.stdout,
            out.stderr
        );
        let o: Value = serde_json::from_str(&out.stdout).unwrap();
        assert_eq!(o["reproduced"], TICKS, "{name} {extra:?}: {o}");
        assert_eq!(o["commands"], TICKS, "{name} {extra:?}: {o}");
    }
}

#[test]
fn every_machine_gives_one_digest_in_process_and_in_lockstep_and_replays_bit_exact() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("conformance-configs").unwrap();
    for kind in MachineKind::ALL {
        lockstep_digest_and_replay(kind, &config_of(kind, &dir));
    }
}

#[test]
fn a_builtin_controller_of_another_machine_is_refused_naming_both() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir("conformance-foreign").unwrap();
    let maglev = bin_dir().join("maglev");
    for plant in MachineKind::ALL {
        for other in MachineKind::ALL.into_iter().filter(|k| *k != plant) {
            // The other machine's built-in controller: its own config, the run's
            // namespace, nonce and files (the launcher's environment).
            let cmd = format!(
                "env MAGLEV_CONFIG='{}' '{}' controller",
                config_of(other, &dir).display(),
                maglev.display()
            );
            let cfg = config_of(plant, &dir);
            let cfg = cfg.to_string_lossy();
            let args = ["--config", &*cfg, "--mode", "lockstep", "--ticks", "2000"];
            let mut args = args.to_vec();
            args.extend(["--controller-cmd", &cmd]);
            let label = format!("conf-foreign-{}-{}", plant.name(), other.name());
            let (r, code) = maglev_e2e::maglev_run(&label, &args).unwrap();
            assert_eq!(code, 2, "{label}: {r:#}");
            let log = maglev_e2e::run_log(&r, "controller");
            let says = format!(
                "this process is for the {} machine, the plant simulates the {} machine",
                other.name(),
                plant.name()
            );
            assert!(log.contains(&says), "{label}: {log}");
            assert_ne!(r["stable"], true, "{label}");
        }
    }
}
