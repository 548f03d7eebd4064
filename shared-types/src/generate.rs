//! Text generated from the field tables: the Python `ctypes` mirrors, the C header
//! and the contract document. `maglev contract write` writes them to
//! `sdk/python/maglev_sdk/contract.py`, `sdk/c/maglev_contract.h` and
//! `docs/contract.md`; a test of this crate fails when a checked-in copy differs.

use std::fmt::Write as _;

use crate::desc::{FieldDesc, PayloadDesc};
use crate::{
    CONTRACT_VERSION, HANDSHAKE_MAGIC, LATERAL_CURRENTS, PAYLOADS, PLANT_FLAG_OUT_OF_LIMITS,
    PLANT_FLAG_SAFE_STATE, Stream, TYPE_NAME_LEN, event_kind, rt_request, runner, service_id,
    status,
};

/// A named integer constant of the contract, with its meaning.
#[derive(Debug, Clone)]
pub struct Constant {
    /// Name, upper case, as in the mirrors.
    pub name: String,
    /// Value.
    pub value: u64,
    /// Meaning.
    pub doc: &'static str,
}

fn c(name: &str, value: u64, doc: &'static str) -> Constant {
    Constant {
        name: name.to_string(),
        value,
        doc,
    }
}

/// Groups of constants: (group title, constants).
pub fn constants() -> Vec<(&'static str, Vec<Constant>)> {
    let ek = |k: u32, doc| {
        let name = format!("EVENT_{}", event_kind::name(k).to_uppercase());
        c(&name, u64::from(k), doc)
    };
    let rq = |r: u32| {
        let name = rt_request::name(r).to_uppercase().replace(' ', "_");
        c(
            &format!("RT_REQUEST_{name}"),
            u64::from(r),
            rt_request::name(r),
        )
    };
    vec![
        (
            "contract",
            vec![
                c(
                    "CONTRACT_VERSION",
                    u64::from(CONTRACT_VERSION),
                    "version of the whole contract",
                ),
                c(
                    "HANDSHAKE_MAGIC",
                    HANDSHAKE_MAGIC,
                    "Handshake.magic: MAGLEVHS as a little-endian u64",
                ),
                c(
                    "LATERAL_CURRENTS",
                    LATERAL_CURRENTS as u64,
                    "control currents per command: A_U, B_U, C_U, A_L, B_L, C_L",
                ),
                c(
                    "TYPE_NAME_LEN",
                    TYPE_NAME_LEN as u64,
                    "bytes of the NUL-padded type names of the handshake",
                ),
            ],
        ),
        (
            "ActuatorCommand.status bits",
            vec![
                c(
                    "STATUS_SATURATED",
                    u64::from(status::SATURATED),
                    "a PID output hit its limit",
                ),
                c(
                    "STATUS_CURRENT_LIMITED",
                    u64::from(status::CURRENT_LIMITED),
                    "the thermal limit scaled the currents down",
                ),
                c(
                    "STATUS_SAFE_STATE",
                    u64::from(status::SAFE_STATE),
                    "the controller asks for its safe state",
                ),
                c(
                    "STATUS_BAD_INPUT",
                    u64::from(status::BAD_INPUT),
                    "the frame was invalid; the last good output is held",
                ),
            ],
        ),
        (
            "PlantTruth.flags bits",
            vec![
                c(
                    "PLANT_FLAG_SAFE_STATE",
                    u64::from(PLANT_FLAG_SAFE_STATE),
                    "the plant applied its safe state (zero currents) this tick",
                ),
                c(
                    "PLANT_FLAG_OUT_OF_LIMITS",
                    u64::from(PLANT_FLAG_OUT_OF_LIMITS),
                    "the rotor is beyond a mechanical limit",
                ),
            ],
        ),
        (
            "service ids (LoopStats.service, Event.service)",
            vec![
                c("SERVICE_PLANT", u64::from(service_id::PLANT), "the plant"),
                c(
                    "SERVICE_CONTROLLER",
                    u64::from(service_id::CONTROLLER),
                    "the controller",
                ),
                c(
                    "SERVICE_LOGGER",
                    u64::from(service_id::LOGGER),
                    "the logger",
                ),
                c(
                    "SERVICE_LAUNCHER",
                    u64::from(service_id::LAUNCHER),
                    "the launcher (events only)",
                ),
            ],
        ),
        (
            "runner kinds (Handshake.runner)",
            vec![
                c(
                    "RUNNER_OTHER",
                    u64::from(runner::OTHER),
                    "unknown or hand-written",
                ),
                c(
                    "RUNNER_BUILTIN",
                    u64::from(runner::BUILTIN),
                    "maglev controller",
                ),
                c(
                    "RUNNER_RUST_SDK",
                    u64::from(runner::RUST_SDK),
                    "maglev_controller::serve",
                ),
                c(
                    "RUNNER_PYTHON_SDK",
                    u64::from(runner::PYTHON_SDK),
                    "maglev_sdk.run",
                ),
                c(
                    "RUNNER_C",
                    u64::from(runner::C),
                    "C or C++ with maglev_contract.h",
                ),
            ],
        ),
        (
            "event kinds (Event.kind)",
            vec![
                ek(event_kind::SERVICE_START, "a service started"),
                ek(event_kind::SERVICE_STOP, "a service stopped"),
                ek(event_kind::DEADLINE_MISS, "no command by the next deadline"),
                ek(
                    event_kind::SAFE_STATE_ENTER,
                    "the plant entered its safe state",
                ),
                ek(event_kind::SAFE_STATE_EXIT, "the plant left its safe state"),
                ek(
                    event_kind::CONTROLLER_LOST,
                    "the bound controller disappeared",
                ),
                ek(event_kind::OVERRUN, "the loop overran"),
                ek(event_kind::RT_REFUSED, "a real-time request was refused"),
                ek(
                    event_kind::CONTROLLER_BOUND,
                    "the plant bound the announced controller",
                ),
                ek(
                    event_kind::COMMAND_REJECTED,
                    "a command from another publisher was rejected",
                ),
                ek(
                    event_kind::COMMAND_INVALID,
                    "a non-finite command was rejected",
                ),
                ek(
                    event_kind::COMMAND_CLAMPED,
                    "a command beyond the thermal limit was scaled down",
                ),
                ek(event_kind::HANDSHAKE_REFUSED, "an announcement was refused"),
                ek(
                    event_kind::NON_FINITE_STATE,
                    "the plant state or a sensor became non-finite",
                ),
                ek(event_kind::TOUCHDOWN, "the rotor touched a backup bearing"),
                ek(event_kind::LIFTOFF, "the rotor left the backup bearings"),
                ek(
                    event_kind::CONTROLLER_RESTARTED,
                    "the launcher restarted the controller",
                ),
                ek(
                    event_kind::RELEVITATED,
                    "the rotor is levitated again after a controller loss",
                ),
                ek(
                    event_kind::PLANT_LOST,
                    "a service saw the plant's process end",
                ),
            ],
        ),
        (
            "real-time requests (Event.a[0] of rt_refused)",
            [
                rt_request::CORE_AFFINITY,
                rt_request::SCHED_FIFO,
                rt_request::MLOCKALL,
                rt_request::TIMER_SLACK,
                rt_request::CPU_DMA_LATENCY,
                rt_request::SCHED_OTHER,
            ]
            .into_iter()
            .map(rq)
            .collect(),
        ),
    ]
}

fn wrap(text: &str, width: usize, prefix: &str) -> String {
    let mut out = String::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        if !line.is_empty() && prefix.len() + line.len() + 1 + word.len() > width {
            let _ = writeln!(out, "{prefix}{line}");
            line.clear();
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(word);
    }
    if !line.is_empty() {
        let _ = writeln!(out, "{prefix}{line}");
    }
    out
}

const GENERATED: &str = "Generated by `maglev contract write` from the field tables in shared-types/src/lib.rs: do not edit.";

fn python_type(f: &FieldDesc) -> String {
    if f.array {
        format!("{} * {}", f.kind.ctypes(), f.len)
    } else {
        f.kind.ctypes().to_string()
    }
}

/// The Python module of `ctypes` mirrors (`sdk/python/maglev_sdk/contract.py`).
pub fn python() -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "\"\"\"maglev-rt wire contract, version {CONTRACT_VERSION}: ctypes mirrors of the Rust payloads.\n\n{}\n\"\"\"\n",
        wrap(GENERATED, 88, "").trim_end()
    );
    o.push_str("# ruff: noqa: E501\nimport ctypes\n\n");
    for (group, consts) in constants() {
        let _ = writeln!(o, "# {group}");
        for k in consts {
            let _ = writeln!(o, "{} = {}  # {}", k.name, k.value, k.doc);
        }
        o.push('\n');
    }
    o.push_str("STREAMS = {\n");
    for s in Stream::ALL {
        let _ = writeln!(
            o,
            "    \"{}\": (\"{}\", {}, {}),  # (payload, history, max publishers)",
            s.suffix(),
            s.payload_for(crate::MachineKind::Cone.desc()).name,
            s.history(),
            s.max_publishers()
        );
    }
    o.push_str("}\n\"\"\"Service `maglev/<namespace>/<key>` of each stream.\"\"\"\n\n\n");
    for p in PAYLOADS {
        let _ = writeln!(o, "class {}(ctypes.Structure):", p.name);
        let _ = write!(o, "    \"\"\"");
        let doc = wrap(&p.doc_line(), 84, "    ");
        let _ = writeln!(o, "{}\n    \"\"\"\n", doc.trim_start().trim_end());
        o.push_str("    _fields_ = [\n");
        for f in p.fields {
            let _ = writeln!(o, "        (\"{}\", {}),", f.name, python_type(f));
        }
        o.push_str("    ]\n");
        o.push_str("    UNITS = {\n");
        for f in p.fields {
            let _ = writeln!(o, "        \"{}\": \"{}\",", f.name, f.unit);
        }
        o.push_str("    }\n    \"\"\"Unit of each field (`1`: a count, `-`: bits, ids or padding).\"\"\"\n\n");
        let _ = writeln!(
            o,
            "    @staticmethod\n    def type_name() -> str:\n        \"\"\"The iceoryx2 type name, as the Rust side declares it.\"\"\"\n        return \"{}\"\n\n",
            p.type_name
        );
    }
    for p in PAYLOADS {
        let _ = writeln!(
            o,
            "assert ctypes.sizeof({0}) == {1} and ctypes.alignment({0}) == {2}, \"{0} layout\"",
            p.name, p.size, p.align
        );
    }
    o
}

fn c_field(f: &FieldDesc) -> String {
    if f.array {
        format!("{} {}[{}];", f.kind.c(), f.name, f.len)
    } else {
        format!("{} {};", f.kind.c(), f.name)
    }
}

/// The C header (`sdk/c/maglev_contract.h`), C99 and C++.
pub fn c_header() -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "/* maglev-rt wire contract, version {CONTRACT_VERSION}: the payloads as C structs.\n *\n{} */",
        wrap(GENERATED, 80, " * ")
    );
    o.push_str("#ifndef MAGLEV_CONTRACT_H\n#define MAGLEV_CONTRACT_H\n\n#include <stdint.h>\n\n");
    for (group, consts) in constants() {
        let _ = writeln!(o, "/* {group} */");
        for k in consts {
            let _ = writeln!(
                o,
                "#define MAGLEV_{} {}ULL /* {} */",
                k.name, k.value, k.doc
            );
        }
        o.push('\n');
    }
    for p in PAYLOADS {
        let _ = writeln!(
            o,
            "{}",
            wrap(&p.doc_line(), 80, "/* ")
                .trim_end()
                .replace("\n/* ", "\n * ")
        );
        let _ = writeln!(
            o,
            " * iceoryx2 type name: \"{}\", {} bytes, aligned to {}. */",
            p.type_name, p.size, p.align
        );
        let _ = writeln!(o, "typedef struct maglev_{} {{", p.name);
        for f in p.fields {
            let doc = format!("{} [{}]", f.doc_line(), f.unit);
            let _ = write!(
                o,
                "{}",
                wrap(&doc, 80, "    /* ")
                    .replace("\n    /* ", "\n     * ")
                    .trim_end()
            );
            let _ = writeln!(o, " */\n    {}", c_field(f));
        }
        let _ = writeln!(o, "}} maglev_{};\n", p.name);
        let _ = writeln!(
            o,
            "#define MAGLEV_{}_TYPE_NAME \"{}\"",
            p.name.to_uppercase(),
            p.type_name
        );
        let _ = writeln!(
            o,
            "#define MAGLEV_{}_SIZE {}\n",
            p.name.to_uppercase(),
            p.size
        );
    }
    o.push_str("#if defined(__cplusplus)\n#define MAGLEV_STATIC_ASSERT static_assert\n#else\n#define MAGLEV_STATIC_ASSERT _Static_assert\n#endif\n");
    for p in PAYLOADS {
        let _ = writeln!(
            o,
            "MAGLEV_STATIC_ASSERT(sizeof(maglev_{0}) == {1}, \"maglev_{0} layout\");",
            p.name, p.size
        );
    }
    o.push_str("\n#endif /* MAGLEV_CONTRACT_H */\n");
    o
}

fn md_type(f: &FieldDesc) -> String {
    if f.array {
        format!("`[{}; {}]`", f.kind.rust(), f.len)
    } else {
        format!("`{}`", f.kind.rust())
    }
}

/// The contract document (`docs/contract.md`).
pub fn markdown() -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "# The maglev-rt wire contract, version {CONTRACT_VERSION}\n"
    );
    let _ = writeln!(o, "{}", wrap(GENERATED, 88, "").trim_end());
    o.push_str(
        "\nEvery payload is `#[repr(C)]`, little-endian, with explicit padding; offsets \
         and sizes are in bytes. A unit of `1` marks a count, `-` a bit set, an id or \
         padding. How a controller uses these streams: [controllers.md](controllers.md).\n\n",
    );
    o.push_str("## Streams\n\nService name `maglev/<namespace>/<stream>`; all are created by the plant.\n\n");
    o.push_str(
        "The sensor, command and truth streams carry the types of the run's machine \
                (the run config's `machine`); the others are the same for every machine.\n\n",
    );
    o.push_str("| stream | machine | payload | iceoryx2 type name | size | history | max publishers |\n| --- | --- | --- | --- | ---: | ---: | ---: |\n");
    for (s, machine, p) in Stream::ALL.iter().flat_map(|s| {
        let shared = s.payload_for(crate::MachineKind::Cone.desc())
            == s.payload_for(crate::MachineKind::MbMotor.desc());
        crate::MachineKind::ALL
            .iter()
            .filter(move |m| !shared || **m == crate::MachineKind::Cone)
            .map(move |m| {
                (
                    s,
                    if shared { "all" } else { m.name() },
                    s.payload_for(m.desc()),
                )
            })
    }) {
        let _ = writeln!(
            o,
            "| `{}` | {machine} | [`{}`](#{}) | `{}` | {} | {} | {} |",
            s.suffix(),
            p.name,
            p.name.to_lowercase(),
            p.type_name,
            p.size,
            s.history(),
            s.max_publishers()
        );
    }
    o.push('\n');
    for p in PAYLOADS {
        let _ = writeln!(o, "## {}\n", p.name);
        let _ = writeln!(
            o,
            "{}\n\nType name `{}`, {} bytes, alignment {}.\n",
            wrap(&p.doc_line(), 88, "").trim_end(),
            p.type_name,
            p.size,
            p.align
        );
        o.push_str(
            "| offset | field | type | unit | meaning |\n| ---: | --- | --- | --- | --- |\n",
        );
        for f in p.fields {
            let _ = writeln!(
                o,
                "| {} | `{}` | {} | {} | {} |",
                f.offset,
                f.name,
                md_type(f),
                f.unit,
                f.doc_line().replace('|', "\\|")
            );
        }
        o.push('\n');
    }
    o.push_str("## Constants\n\n");
    for (group, consts) in constants() {
        let _ = writeln!(
            o,
            "### {group}\n\n| name | value | meaning |\n| --- | ---: | --- |"
        );
        for k in consts {
            let _ = writeln!(o, "| `{}` | {} | {} |", k.name, k.value, k.doc);
        }
        o.push('\n');
    }
    o
}

/// The generated files, relative to the repository root, with their contents.
pub fn files() -> [(&'static str, String); 3] {
    [
        ("sdk/python/maglev_sdk/contract.py", python()),
        ("sdk/c/maglev_contract.h", c_header()),
        ("docs/contract.md", markdown()),
    ]
}

/// The payload called `name`.
pub fn payload(name: &str) -> Option<&'static PayloadDesc> {
    PAYLOADS.into_iter().find(|p| p.name == name)
}

#[cfg(test)]
mod tests {
    #[test]
    fn checked_in_mirrors_and_docs_match_the_field_tables() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        for (path, want) in super::files() {
            let have = std::fs::read_to_string(root.join(path)).unwrap_or_default();
            assert!(
                have == want,
                "{path} is out of date with the field tables: run `cargo run --release --bin maglev -- contract write`"
            );
        }
    }
}
