//! The PyTorch reference beside a Rust bench: runs `benches/pytorch_reference.py CASE` with the
//! bench's thread count and returns its JSON. Skipped, with the reason, where `torch` does not
//! import (CI needs no torch); `SELECTFUSION_PYTHON` picks the interpreter (default `python3`),
//! `SELECTFUSION_NO_TORCH=1` skips it.

use std::process::Command;

/// The reference's result for `case`, or why it did not run.
pub fn run(case: &str, threads: usize) -> Result<serde_json::Value, String> {
    if std::env::var_os("SELECTFUSION_NO_TORCH").is_some() {
        return Err("SELECTFUSION_NO_TORCH is set".into());
    }
    let python = std::env::var("SELECTFUSION_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/pytorch_reference.py");
    let out = Command::new(&python)
        .args([script, case, "--json", "--threads", &threads.to_string()])
        .output()
        .map_err(|e| format!("{python}: {e}"))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err.lines().last().unwrap_or("no output");
        return Err(format!("{script} {case}: {last}"));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().last().unwrap_or("");
    serde_json::from_str(line).map_err(|e| format!("{script} {case}: {e} in {line:?}"))
}

/// The reference's `ms` for `case`, or why there is none.
#[allow(dead_code)]
pub fn ms(case: &str, threads: usize) -> Result<f64, String> {
    run(case, threads)?
        .get("ms")
        .and_then(|v| v.as_f64())
        .ok_or_else(|| format!("{case}: no \"ms\" in the reference's output"))
}
