//! The generated mirrors of the contract agree with the Rust layout, field by
//! field: the C header compiled by the C compiler and the Python `ctypes` classes
//! report the same sizes and offsets as `maglev contract show` (the field tables).

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::fmt::Write as _;
use std::process::Command;
use std::time::Duration;

use maglev_e2e::{python, repo_root, run, scratch_dir};
use serde_json::Value;

const T: Duration = Duration::from_secs(60);

fn tables() -> Value {
    let out = run("maglev", &["contract", "show"], T).unwrap();
    assert!(out.status.success(), "{}", out.stderr);
    serde_json::from_str(&out.stdout).unwrap()
}

/// `name size` and `name.field offset` lines, as the tables give them.
fn expected(t: &Value) -> String {
    let mut s = String::new();
    for p in t["payloads"].as_array().unwrap() {
        let name = p["name"].as_str().unwrap();
        let _ = writeln!(s, "{name} {}", p["size"]);
        for f in p["fields"].as_array().unwrap() {
            let _ = writeln!(s, "{name}.{} {}", f["name"].as_str().unwrap(), f["offset"]);
        }
    }
    s
}

#[test]
fn the_c_header_has_the_rust_layout() {
    let t = tables();
    let mut prog = String::from(
        "#include <stddef.h>\n#include <stdio.h>\n#include \"maglev_contract.h\"\nint main(void) {\n",
    );
    for p in t["payloads"].as_array().unwrap() {
        let name = p["name"].as_str().unwrap();
        let _ = writeln!(prog, "  printf(\"{name} %zu\\n\", sizeof(maglev_{name}));");
        for f in p["fields"].as_array().unwrap() {
            let field = f["name"].as_str().unwrap();
            let _ = writeln!(
                prog,
                "  printf(\"{name}.{field} %zu\\n\", offsetof(maglev_{name}, {field}));"
            );
        }
    }
    prog.push_str("  return 0;\n}\n");
    let dir = scratch_dir("c-header").unwrap();
    let src = dir.join("layout.c");
    let exe = dir.join("layout");
    std::fs::write(&src, prog).unwrap();
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let Ok(built) = Command::new(&cc)
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-pedantic", "-I"])
        .arg(repo_root().join("sdk/c"))
        .arg(&src)
        .arg("-o")
        .arg(&exe)
        .output()
    else {
        eprintln!("SKIPPED: no C compiler `{cc}` on this machine: the C header is not checked");
        return;
    };
    assert!(
        built.status.success(),
        "{}",
        String::from_utf8_lossy(&built.stderr)
    );
    let out = Command::new(&exe).output().unwrap();
    assert_eq!(String::from_utf8_lossy(&out.stdout), expected(&t));
}

#[test]
fn the_python_mirrors_have_the_rust_layout_and_type_names() {
    let t = tables();
    let script = r#"
import json, sys
sys.path.insert(0, sys.argv[1])
from maglev_sdk import contract as c
tables = json.load(sys.stdin)
for p in tables["payloads"]:
    cls = getattr(c, p["name"])
    assert cls.type_name() == p["type_name"], (cls.type_name(), p["type_name"])
    print(p["name"], __import__("ctypes").sizeof(cls))
    for f in p["fields"]:
        assert cls.UNITS[f["name"]] == f["unit"], f["name"]
        print(f"{p['name']}.{f['name']}", getattr(cls, f["name"]).offset)
"#;
    let mut child = Command::new(python().unwrap_or_else(|e| panic!("{e}")))
        .arg("-c")
        .arg(script)
        .arg(repo_root().join("sdk/python"))
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    {
        use std::io::Write as _;
        let mut stdin = child.stdin.take().unwrap();
        stdin.write_all(t.to_string().as_bytes()).unwrap();
    }
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(String::from_utf8_lossy(&out.stdout), expected(&t));
}
