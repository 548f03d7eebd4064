//! `maglev contract …`: the wire contract's field tables, and the files
//! generated from them (Python mirrors, C header, docs/contract.md).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Subcommand;
use serde_json::{Value, json};

/// `maglev contract …`
#[derive(Debug, Subcommand)]
pub enum ContractCommand {
    /// Print the field tables as JSON: every payload with its iceoryx2 type name,
    /// size, alignment and fields (name, type, length, offset, unit, meaning).
    Show,
    /// Regenerate the files made from the field tables under ROOT (default: the
    /// repository containing the working directory): the Python mirrors
    /// (sdk/python/maglev_sdk/contract.py), the C header (sdk/c/maglev_contract.h),
    /// docs/contract.md and the JSON Schema of a controller's statistics file
    /// (docs/controller-stats.schema.json).
    Write {
        /// Repository root.
        #[arg(long, value_name = "DIR")]
        root: Option<PathBuf>,
    },
    /// Print one generated file: python, c or markdown.
    Print {
        /// Which file.
        #[arg(value_parser = ["python", "c", "markdown"])]
        what: String,
    },
}

/// Runs `maglev contract`.
pub fn run(c: ContractCommand, out: &mut dyn Write) -> Result<u8> {
    use maglev_types::generate;
    match c {
        ContractCommand::Show => {
            let payloads: Vec<Value> = maglev_types::PAYLOADS
                .iter()
                .map(|p| {
                    let fields: Vec<Value> = p
                        .fields
                        .iter()
                        .map(|f| {
                            json!({"name": f.name, "type": f.kind.rust(), "len": f.len,
                                   "array": f.array, "offset": f.offset, "size": f.size(),
                                   "unit": f.unit, "doc": f.doc_line()})
                        })
                        .collect();
                    json!({"name": p.name, "type_name": p.type_name, "size": p.size,
                           "align": p.align, "doc": p.doc_line(), "fields": fields})
                })
                .collect();
            let streams: Vec<Value> = maglev_types::Stream::ALL
                .iter()
                .map(|s| {
                    json!({"stream": s.suffix(), "payload": s.payload_for(&<maglev_types::Cone as maglev_types::Machine>::DESC).name,
                           "payload_by_machine": maglev_types::MachineKind::ALL.iter()
                               .map(|m| (m.name().to_string(), json!(s.payload_for(m.desc()).name)))
                               .collect::<serde_json::Map<_, _>>(),
                           "history": s.history(), "max_publishers": s.max_publishers()})
                })
                .collect();
            writeln!(
                out,
                "{}",
                serde_json::to_string_pretty(&json!({
                    "contract_version": maglev_types::CONTRACT_VERSION,
                    "payloads": payloads,
                    "streams": streams,
                }))?
            )?;
        }
        ContractCommand::Write { root } => {
            let root = match root {
                Some(r) => r,
                None => maglev_sim::run::default_config_path()
                    .and_then(|p| p.parent().and_then(|d| d.parent()).map(PathBuf::from))
                    .context("no repository found above the working directory (it has deploy/default.toml); pass --root")?,
            };
            let schema = (
                maglev_runtime::stats::CONTROLLER_STATS_SCHEMA,
                maglev_runtime::stats::controller_stats_schema(),
            );
            for (rel, text) in generate::files().into_iter().chain([schema]) {
                let path = root.join(rel);
                if let Some(d) = path.parent() {
                    maglev_runtime::files::dir(d)?;
                }
                maglev_runtime::files::write(&path, text)?;
                writeln!(out, "wrote {}", path.display())?;
            }
        }
        ContractCommand::Print { what } => {
            let text = match what.as_str() {
                "python" => generate::python(),
                "c" => generate::c_header(),
                _ => generate::markdown(),
            };
            write!(out, "{text}")?;
        }
    }
    Ok(0)
}
