//! # maglev: launcher and in-process simulator of maglev-rt
//!
//! The `maglev` binary's library: scenario files ([`scenario`]), the closed loop in
//! one process ([`sim`]), the machines it runs ([`machines`]), scenario metrics ([`metrics`]), CSV and PNG outputs
//! ([`output`], [`plot`]), the multi-process launcher ([`launcher`], `maglev run`), replay of a
//! recording ([`replay`]), long supervised runs ([`soak`]) and the command line
//! ([`cli`]). `main` only parses the
//! arguments and calls [`cli::run`].

pub mod cli;
pub mod launcher;
pub mod replay;
pub mod replay_process;
pub mod soak;
pub mod via_zenoh;
