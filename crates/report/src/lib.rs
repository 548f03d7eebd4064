//! # maglev-report: a run folder, read once into a typed report
//!
//! What a run leaves in its folder (the resolved `config.toml`, the services'
//! statistics files, the launcher's `launcher.json`, the logger's `run.mcap` and
//! the `*.hlog` interval logs) is read into one [`run_report::RunReport`], and
//! everything the user sees is rendered from that struct:
//! - [`recording`]: `run.mcap` decoded once ([`recording::McapSummary`]) and the
//!   interval logs;
//! - [`run_report`]: the typed report, its parts and the records the launcher
//!   writes;
//! - [`files`]: `report.json`, `report.md` and the PNG figures
//!   (`maglev report DIR` rebuilds them from the folder alone);
//! - [`summary`]: the console summary and the exit status;
//! - [`plot`] and [`output`]: PNG figures, and a scenario's CSV and PNG outputs.

pub mod files;
pub mod output;
pub mod peers;
pub mod plot;
pub mod recording;
pub mod records;
pub mod run_report;
pub mod summary;
