//! The report built from synthetic run folders, every field checked against the
//! values written into the folder.

use maglev_runtime::config::Mode;
use maglev_runtime::stats::{
    BoundController, ControllerFigures, LoggerFigures, PlantFigures, StreamLog,
};

use super::*;

fn pct(base: u64) -> Percentiles {
    Percentiles {
        count: 10,
        p50: base,
        p90: base + 1,
        p99: base + 2,
        p999: base + 3,
        p9999: base + 4,
        max: base + 5,
        min: base - 1,
    }
}

fn stats<X>(service: &str, pid: u32, ticks: u64, extra: X) -> ServiceStats<X> {
    ServiceStats {
        service: service.into(),
        pid,
        rt: Default::default(),
        ticks,
        deadline_misses: u64::from(pid) + 1,
        overruns: u64::from(pid) + 2,
        period_jitter_ns: pct(u64::from(pid) * 10),
        exec_ns: pct(u64::from(pid) * 100),
        extra,
    }
}

/// A lockstep run folder of the default config, no recording, with every
/// figure of the three statistics files set to a distinct value.
fn folder() -> RunFolder {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/default.toml");
    let req = maglev_sim::run::ConfigRequest {
        file: Some(config),
        mode: Some(Mode::Lockstep),
        ticks: Some(1000),
        ..Default::default()
    };
    let cfg = maglev_sim::run::resolve(&req).unwrap();
    let names: Vec<&str> = cfg
        .machine
        .desc()
        .excursions
        .iter()
        .map(|e| e.name)
        .collect();
    let plant = PlantFigures {
        digest: "ab".repeat(32),
        wall_s: 0.25,
        stale_ticks: 17,
        safe_state_ticks: 3,
        controller: BoundController {
            pid: 42,
            runner: "rust-sdk".into(),
            contract_version: 4,
            lost_at_tick: Some(600),
            bindings: 2,
            ..Default::default()
        },
        frames_published: 1000,
        truth_published: 1000,
        rejected_commands: 4,
        invalid_commands: 5,
        clamped_commands: 6,
        future_tick_commands: 7,
        relevitation_s: vec![0.125],
        sensor_to_command_ns: pct(1000),
        frame_to_command_publish_ns: pct(2000),
        command_hop_ns: pct(3000),
        touchdowns: 0,
        touchdown_ticks: 0,
        excursions: names.iter().map(|n| (n.to_string(), Some(1e-6))).collect(),
        ..Default::default()
    };
    let log = |received, not_recorded| StreamLog {
        received,
        not_recorded,
        ..Default::default()
    };
    let logger = LoggerFigures {
        streams: maglev_runtime::stats::LoggedStreams {
            sensor: log(995, 0),
            command: log(990, 0),
            truth: log(1000, 900),
        },
        truth_every: 10,
        ..Default::default()
    };
    RunFolder {
        cfg,
        mcap: None,
        mcap_problem: None,
        mcap_problem_damage: Vec::new(),
        bridge_pid: None,
        stats: StatsFiles {
            plant: Some(stats("plant", 7, 1000, plant)),
            controller: Some(stats("controller", 8, 990, ControllerFigures::default())),
            logger: Some(stats("logger", 9, 321, logger)),
        },
        hists: BTreeMap::new(),
        launcher: LauncherRecord::default(),
        bridge: None,
    }
}

#[test]
fn every_figure_comes_from_the_file_it_was_written_to() {
    let r = RunReport::build(&folder());
    assert_eq!(r.mode, "lockstep");
    assert_eq!(r.ticks_requested, 1000);
    assert_eq!(r.stable, Some(true));
    assert_eq!(r.simulated_s, Some(0.1));
    assert_eq!(r.wall_s, Some(0.25));
    assert_eq!(r.digest.as_deref(), Some("ab".repeat(32).as_str()));
    assert_eq!((r.stale_ticks, r.safe_state_ticks), (Some(17), Some(3)));
    let c = &r.commands;
    let counts = (c.rejected, c.invalid, c.clamped, c.future_tick);
    assert_eq!(counts, (Some(4), Some(5), Some(6), Some(7)));
    let ctl = &r.controller;
    assert!(ctl.bound);
    assert_eq!((ctl.pid, ctl.contract_version), (Some(42), Some(4)));
    assert_eq!(ctl.runner.as_deref(), Some("rust-sdk"));
    assert_eq!((ctl.lost_at_tick, ctl.bindings), (Some(600), 2));
    assert_eq!(ctl.relevitation_s, [0.125]);
    assert_eq!(r.touchdown.contacts, Some(0));
    for e in &r.excursions {
        assert_eq!(e.max, Some(1e-6), "{}", e.name);
    }
    for (svc, pid) in [("plant", 7), ("controller", 8), ("logger", 9)] {
        let s = r.services[svc].as_ref().unwrap();
        assert_eq!(s.pid, Some(pid), "{svc}");
        assert_eq!(s.deadline_misses, Some(pid + 1), "{svc}");
        assert_eq!(s.overruns, Some(pid + 2), "{svc}");
        assert_eq!(s.period_jitter_ns, Some(pct(pid * 10)), "{svc}");
        assert_eq!(s.exec_ns, Some(pct(pid * 100)), "{svc}");
        assert!(s.final_stats, "{svc}");
    }
    let l = &r.closed_loop;
    assert_eq!(l.sensor_to_command_ns, Some(pct(1000)));
    assert_eq!(l.frame_to_command_publish_ns, Some(pct(2000)));
    assert_eq!(l.command_hop_ns, Some(pct(3000)));
    assert_eq!(l.controller_compute_ns, Some(pct(800)));
}

#[test]
fn lost_is_published_less_recorded_less_left_out_on_purpose() {
    let r = RunReport::build(&folder());
    // No recording: recorded = received less left out (995, 990, 100).
    let rec = &r.recorded_by_stream;
    assert_eq!(
        (rec.sensor, rec.command, rec.truth),
        (Some(995), Some(990), Some(100))
    );
    let out = &r.not_recorded_by_stream;
    assert_eq!(
        (out.sensor, out.command, out.truth),
        (Some(0), Some(0), Some(900))
    );
    let lost = &r.lost_by_stream;
    assert_eq!(
        (lost.sensor, lost.command, lost.truth),
        (Some(5), Some(0), Some(0))
    );
    assert_eq!(r.lost_samples, Some(5));
    // Without the logger's file nothing can be called lost or not.
    let mut f = folder();
    f.stats.logger = None;
    assert_eq!(RunReport::build(&f).lost_samples, None);
}
