//! Progress bars: the CLI renders the library's progress callbacks and events as indicatif bars.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar over `len` frames, prefixed with `what` (`rendering`, `running`, ...).
pub fn frames_bar(len: u64, what: &str) -> ProgressBar {
    styled(
        len,
        &format!("{what} {{bar:40}} {{pos}}/{{len}} frames, {{per_sec}}, ETA {{eta}}"),
    )
}

/// A bar of `len` items with an indicatif template.
pub fn styled(len: u64, template: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb
}
