//! `maglev report DIR`: rebuilds a run folder's report.json, report.md and figures
//! from its files alone, and prints the summary.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

/// `maglev report …`
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The run folder (written by `maglev run`).
    pub dir: PathBuf,
    /// Print report.json instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// Replace a report built from the complete recording by one of a truncated
    /// run.mcap (without it, a truncated file never overwrites a better report).
    #[arg(long)]
    pub force: bool,
    /// The config file the services ran with, for a folder they wrote without a
    /// `config.toml` (the systemd units of deploy/ write none): resolved as
    /// `maglev run` resolves it and saved as the folder's `config.toml` first.
    /// Refused if the folder has one.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// `--config FILE`: the folder's `config.toml`, resolved from FILE.
fn write_config(dir: &std::path::Path, file: &std::path::Path) -> Result<()> {
    let path = dir.join("config.toml");
    if path.exists() {
        anyhow::bail!(
            "{} exists: --config is for a run folder without one (as the systemd units write them)",
            path.display()
        );
    }
    let req = maglev_sim::run::ConfigRequest {
        file: Some(file.to_path_buf()),
        ..maglev_sim::run::ConfigRequest::default()
    };
    let resolved = maglev_sim::run::resolve(&req)?;
    maglev_sim::run::validate(&resolved, Some(file))?;
    maglev_runtime::files::write(&path, toml::to_string_pretty(&resolved)?)?;
    Ok(())
}

/// Runs `maglev report`. Exit status 0, or 4 (`damaged_recording`) when run.mcap
/// is damaged or truncated: the report was made from what could be read.
pub fn run(a: &ReportArgs, out: &mut dyn Write) -> Result<u8> {
    if let Some(file) = &a.config {
        write_config(&a.dir, file)?;
    }
    let r = maglev_report::files::write_all(&a.dir, a.force)?;
    if a.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&r)?)?;
    } else {
        r.print_summary(&a.dir, out)?;
        writeln!(
            out,
            "wrote report.json, report.md and figures to {}",
            a.dir.display()
        )?;
    }
    let damaged = r.mcap_damaged.is_some() || r.mcap_truncated;
    Ok(if damaged {
        u8::try_from(maglev_types::exit_status::DAMAGED_RECORDING).unwrap_or(u8::MAX)
    } else {
        0
    })
}
