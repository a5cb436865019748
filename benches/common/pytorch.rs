//! The PyTorch reference beside a Rust bench: runs `benches/pytorch_reference.py CASE` with the
//! bench's thread count and returns its JSON. Skipped, with the reason, where `torch` does not
//! import (CI needs no torch); `SELECTFUSION_PYTHON` picks the interpreter (default `python3`),
//! `SELECTFUSION_NO_TORCH=1` skips it.

use std::process::Command;

/// The reference script.
const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/pytorch_reference.py");

/// The command running the reference's `case` with `threads` threads and `mode` (`--json`,
/// `--serve`), and its interpreter's name; why not where `SELECTFUSION_NO_TORCH` is set.
fn reference(case: &str, threads: usize, mode: &str) -> Result<(Command, String), String> {
    if std::env::var_os("SELECTFUSION_NO_TORCH").is_some() {
        return Err("SELECTFUSION_NO_TORCH is set".into());
    }
    let python = std::env::var("SELECTFUSION_PYTHON").unwrap_or_else(|_| "python3".into());
    let mut command = Command::new(&python);
    command.args([SCRIPT, case, mode, "--threads", &threads.to_string()]);
    Ok((command, python))
}

/// The reference's result for `case`, or why it did not run.
pub fn run(case: &str, threads: usize) -> Result<serde_json::Value, String> {
    let (mut command, python) = reference(case, threads, "--json")?;
    let out = command.output().map_err(|e| format!("{python}: {e}"))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err.lines().last().unwrap_or("no output");
        return Err(format!("{SCRIPT} {case}: {last}"));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().last().unwrap_or("");
    serde_json::from_str(line).map_err(|e| format!("{SCRIPT} {case}: {e} in {line:?}"))
}

/// The reference's `ms` for `case`, or why there is none.
#[allow(dead_code)]
pub fn ms(case: &str, threads: usize) -> Result<f64, String> {
    run(case, threads)?
        .get("ms")
        .and_then(|v| v.as_f64())
        .ok_or_else(|| format!("{case}: no \"ms\" in the reference's output"))
}

/// The reference running as a server (`pytorch_reference.py CASE --serve`), so that a bench
/// can interleave its steps with its own: the machine's speed drifts within minutes, and
/// steps taken turn about see the same machine. The process ends when this is dropped.
#[allow(dead_code)]
pub struct Server {
    child: std::process::Child,
    stdin: std::process::ChildStdin,
    stdout: std::io::BufReader<std::process::ChildStdout>,
}

/// Reads a child's stderr to its end on a thread of its own (a pipe nobody reads would stop the
/// child once full); the thread returns what it read.
fn drain(stderr: Option<std::process::ChildStderr>) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        use std::io::Read;
        let mut err = String::new();
        if let Some(mut stderr) = stderr {
            let _ = stderr.read_to_string(&mut err);
        }
        err
    })
}

#[allow(dead_code)]
impl Server {
    /// Starts the reference's `case` with `threads` threads and waits until it has built the
    /// case and taken its warm-up step; the reasons [`run`] gives where it cannot.
    pub fn start(case: &str, threads: usize) -> Result<Self, String> {
        use std::io::BufRead;
        let (mut command, python) = reference(case, threads, "--serve")?;
        let mut child = command
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .map_err(|e| format!("{python}: {e}"))?;
        let stderr = drain(child.stderr.take());
        let (Some(stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
            return Err(format!("{SCRIPT} {case} --serve: no pipes"));
        };
        let mut server = Self {
            child,
            stdin,
            stdout: std::io::BufReader::new(stdout),
        };
        let mut line = String::new();
        let read = server.stdout.read_line(&mut line);
        if read.map_or(true, |n| n == 0) || !line.contains("\"ready\"") {
            let _ = server.child.kill();
            let err = stderr.join().unwrap_or_default();
            let last = err.lines().last().unwrap_or("no output");
            return Err(format!("{SCRIPT} {case} --serve: {last}"));
        }
        Ok(server)
    }

    /// Runs `n` of the reference's steps and returns each one's time in ms.
    pub fn steps(&mut self, n: usize) -> Result<Vec<f64>, String> {
        use std::io::{BufRead, Write};
        writeln!(self.stdin, "{n}")
            .and_then(|_| self.stdin.flush())
            .map_err(|e| format!("reference server: {e}"))?;
        let mut line = String::new();
        self.stdout
            .read_line(&mut line)
            .map_err(|e| format!("reference server: {e}"))?;
        let v: serde_json::Value = serde_json::from_str(line.trim())
            .map_err(|e| format!("reference server: {e} in {line:?}"))?;
        v.get("ms")
            .and_then(|ms| ms.as_array())
            .map(|ms| ms.iter().filter_map(|t| t.as_f64()).collect())
            .ok_or_else(|| format!("reference server: no \"ms\" in {line:?}"))
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The median of `v` (NaN when empty): of our times, and of the reference's.
#[allow(dead_code)]
pub fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}
