//! # maglev-c: the controller runner behind a C ABI
//!
//! Builds `libmaglev_c.so` (`cargo build --release -p maglev-c`), whose header is
//! `sdk/c/maglev_controller.h`: a C or C++ controller is a step callback (frame
//! in, command out, a user pointer) with optional setup, reset and align
//! callbacks and a name, handed to `maglev_serve` (the cone machine) or
//! `maglev_serve_mb` (the MB motor) from `main`. Everything else is
//! [`maglev_controller::serve_machine_with`], the runner every Rust controller
//! uses: the run config, `[rt.controller]`, the handshake (runner kind `c`),
//! the realtime and lockstep loops, stats, histograms, events, the clean stop.
//!
//! Besides the runner the library gives a C controller what the Rust SDK gives
//! a Rust one: the run config by dotted key, with the defaults of `[run]` and
//! `[controller]` filled in ([`config::Config`]), and the cone machine's view
//! ([`ConeView`]: pose, currents, wrench, reference), with the same
//! floating-point operations, so that a C port of a Rust law is bit-exact.
//!
//! All `unsafe` is in [`ffi`]: the exported functions and the calls of the
//! caller's callbacks.

pub mod config;
pub mod ffi;

use anyhow::{Context, Result};
use maglev_controller::mb::MbControllerConfig;
use maglev_controller::{ControllerConfig, ControllerSettings, MachineView, Reference};
use maglev_types::{Cone, Machine, MbMotorMachine};
use serde::Serialize;

/// A machine a C controller can serve: its `[controller]` settings and whether
/// it has a cone view.
pub trait CMachine: Machine {
    /// The machine's `[controller]` table.
    type Settings: ControllerSettings + Serialize;
    /// The cone machine's view of `settings`; `None` for another machine.
    fn cone(settings: &Self::Settings) -> Result<Option<ConeView>>;
}

impl CMachine for Cone {
    type Settings = ControllerConfig;

    fn cone(settings: &ControllerConfig) -> Result<Option<ConeView>> {
        ConeView::new(settings).map(Some)
    }
}

impl CMachine for MbMotorMachine {
    type Settings = MbControllerConfig;

    fn cone(_: &MbControllerConfig) -> Result<Option<ConeView>> {
        Ok(None)
    }
}

/// The cone machine as a controller sees it (behind `maglev_cone`): the
/// nominal [`MachineView`] of `[controller]` and its reference.
#[derive(Debug, Clone)]
pub struct ConeView {
    /// Pose, currents, wrench.
    pub view: MachineView,
    /// `[controller.reference]`.
    pub reference: Reference,
}

impl ConeView {
    /// The view of the run's `[controller]`.
    pub fn new(cfg: &ControllerConfig) -> Result<ConeView> {
        let view = MachineView::new(&cfg.nominal, cfg.allocation, cfg.current_limit_a)
            .context("the controller's nominal machine ([controller.nominal])")?;
        Ok(ConeView {
            view,
            reference: cfg.reference.clone(),
        })
    }
}
