//! The house's shape, checked like behaviour: no two library modules
//! import each other round about, no module imports one of a higher layer
//! (`tools/imports.py`, the layers of docs/ARCHITECTURE.md), and no
//! function is longer than 80 lines (`tools/fn_lengths.py`).

use std::path::Path;
use std::process::Command;

fn tool(name: &str) -> (bool, String) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new("python3")
        .arg(root.join("tools").join(name))
        .output()
        .unwrap_or_else(|e| panic!("python3 tools/{name}: {e} (CI installs python3)"));
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

#[test]
fn no_import_circles_and_no_upward_imports() {
    let (ok, text) = tool("imports.py");
    assert!(ok, "tools/imports.py:\n{text}");
    assert!(text.contains(" 0 problems"), "{text}");
}

#[test]
fn no_function_is_longer_than_80_lines() {
    let (ok, text) = tool("fn_lengths.py");
    assert!(ok, "tools/fn_lengths.py:\n{text}");
}
