//! # maglev-plant: the plant integrator service (`maglev plant`)
//!
//! The one plant service loop for any machine ([`service`]): it owns the streams,
//! binds the controller that announced itself, checks every command with the
//! model's `check` and the hold rule, steps the model at its control rate and
//! publishes sensor frames, truth and statistics. The models themselves live in
//! `maglev-model`, re-exported here, so `maglev_plant::Plant` and
//! `maglev_plant::model::PlantModel` name the same items as there.

pub use maglev_model::*;

pub mod service;
