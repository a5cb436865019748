//! Line-oriented text readers shared by the format readers: comments, separators, numbers with
//! the file and line in every error, exact decimal-second timestamps.

use super::error::{DataError, Result};
use std::path::Path;

/// One data row of a text file: its 1-based line number and its fields.
#[derive(Debug, Clone)]
pub struct Row<'a> {
    /// 1-based line number in the file.
    pub line: usize,
    /// Fields split on commas and/or whitespace.
    pub fields: Vec<&'a str>,
    /// Whether the line separates its fields with commas (a CSV line).
    pub commas: bool,
}

/// Reads a whole text file, naming it in the error.
pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))
}

/// Data rows of `text`: `#`-comments and blank lines skipped, fields split on `,` and whitespace.
pub fn rows(text: &str) -> impl Iterator<Item = Row<'_>> {
    text.lines().enumerate().filter_map(|(i, line)| {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with('%') {
            return None;
        }
        let fields = line
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|f| !f.is_empty())
            .collect();
        Some(Row {
            line: i + 1,
            fields,
            commas: line.contains(','),
        })
    })
}

impl Row<'_> {
    /// Fails unless the row has at least `n` fields.
    pub fn expect_fields(&self, path: &Path, n: usize) -> Result<()> {
        if self.fields.len() < n {
            return Err(DataError::parse(
                path,
                self.line,
                format!("expected {n} fields, found {}", self.fields.len()),
            ));
        }
        Ok(())
    }

    /// Field `i` as a finite f64.
    pub fn f64(&self, path: &Path, i: usize) -> Result<f64> {
        let s = self.field(path, i)?;
        let v: f64 = s.parse().map_err(|_| {
            DataError::parse(
                path,
                self.line,
                format!("field {}: '{s}' is not a number", i + 1),
            )
        })?;
        if !v.is_finite() {
            return Err(DataError::parse(
                path,
                self.line,
                format!("field {}: value '{s}' is not finite", i + 1),
            ));
        }
        Ok(v)
    }

    /// Fields `start..start+N` as finite f64s.
    pub fn f64s<const N: usize>(&self, path: &Path, start: usize) -> Result<[f64; N]> {
        let mut out = [0.0; N];
        for (k, v) in out.iter_mut().enumerate() {
            *v = self.f64(path, start + k)?;
        }
        Ok(out)
    }

    /// Field `i` as an integer nanosecond timestamp.
    pub fn nanos(&self, path: &Path, i: usize) -> Result<i64> {
        let s = self.field(path, i)?;
        s.parse().map_err(|_| {
            DataError::parse(
                path,
                self.line,
                format!(
                    "field {}: '{s}' is not an integer nanosecond timestamp",
                    i + 1
                ),
            )
        })
    }

    /// Field `i` as decimal seconds, converted exactly to nanoseconds.
    pub fn seconds_as_nanos(&self, path: &Path, i: usize) -> Result<i64> {
        let s = self.field(path, i)?;
        parse_seconds_to_nanos(s).ok_or_else(|| {
            DataError::parse(
                path,
                self.line,
                format!("field {}: '{s}' is not a timestamp in seconds", i + 1),
            )
        })
    }

    /// Field `i` as text.
    pub fn field(&self, path: &Path, i: usize) -> Result<&str> {
        self.fields.get(i).copied().ok_or_else(|| {
            DataError::parse(
                path,
                self.line,
                format!(
                    "expected at least {} fields, found {}",
                    i + 1,
                    self.fields.len()
                ),
            )
        })
    }
}

/// Parses decimal seconds (`1403715274.30214`, `-0.5`, `1e3`) into integer nanoseconds without
/// going through f64 where the text is a plain decimal, so TUM timestamps stay exact.
pub fn parse_seconds_to_nanos(s: &str) -> Option<i64> {
    let s = s.trim();
    if s.contains(['e', 'E']) {
        let v: f64 = s.parse().ok()?;
        return v.is_finite().then(|| (v * 1e9).round() as i64);
    }
    let (neg, body) = match s.strip_prefix('-') {
        Some(rest) => (true, rest),
        None => (false, s.strip_prefix('+').unwrap_or(s)),
    };
    let (int_part, frac_part) = body.split_once('.').unwrap_or((body, ""));
    if int_part.is_empty() && frac_part.is_empty() {
        return None;
    }
    if !int_part.chars().all(|c| c.is_ascii_digit())
        || !frac_part.chars().all(|c| c.is_ascii_digit())
    {
        return None;
    }
    let secs: i64 = if int_part.is_empty() {
        0
    } else {
        int_part.parse().ok()?
    };
    let mut frac_ns: i64 = 0;
    for (k, c) in frac_part.chars().take(9).enumerate() {
        frac_ns += (c as i64 - '0' as i64) * 10i64.pow(8 - k as u32);
    }
    // Round on the tenth digit.
    if frac_part.chars().nth(9).is_some_and(|c| c >= '5') {
        frac_ns += 1;
    }
    let total = secs.checked_mul(1_000_000_000)?.checked_add(frac_ns)?;
    Some(if neg { -total } else { total })
}

/// Parses every data row of `path` with `parse`, then checks that the timestamps (`time_of`)
/// strictly increase, naming the lines at fault.
pub fn read_timed_rows<T>(
    path: &Path,
    parse: impl FnMut(&Row) -> Result<T>,
    time_of: impl Fn(&T) -> i64,
) -> Result<Vec<T>> {
    let (out, times, lines) = parse_timed_rows(path, parse, time_of)?;
    check_strictly_increasing(&path.display().to_string(), &times, &line_labels(&lines))?;
    Ok(out)
}

/// Rows of a file whose timestamps repeat: how many rows carry the timestamp of the row before
/// them, and the line of the first such row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct RepeatedStamps {
    /// Rows whose timestamp equals the previous row's.
    pub count: usize,
    /// 1-based line of the first of them.
    pub first_line: usize,
}

/// Like [`read_timed_rows`], but rows may repeat the previous row's timestamp (as public
/// benchmark trajectories do and evo accepts); they are kept and counted. Timestamps that go
/// back are still an error.
pub fn read_timed_rows_keeping_repeats<T>(
    path: &Path,
    parse: impl FnMut(&Row) -> Result<T>,
    time_of: impl Fn(&T) -> i64,
) -> Result<(Vec<T>, Option<RepeatedStamps>)> {
    let (out, times, lines) = parse_timed_rows(path, parse, time_of)?;
    let mut repeated: Option<RepeatedStamps> = None;
    for i in 1..times.len() {
        if times[i] == times[i - 1] {
            repeated
                .get_or_insert(RepeatedStamps {
                    count: 0,
                    first_line: lines[i],
                })
                .count += 1;
        } else if times[i] < times[i - 1] {
            check_strictly_increasing(&path.display().to_string(), &times, &line_labels(&lines))?;
        }
    }
    Ok((out, repeated))
}

/// Parsed rows, their timestamps, and their 1-based line numbers.
fn parse_timed_rows<T>(
    path: &Path,
    mut parse: impl FnMut(&Row) -> Result<T>,
    time_of: impl Fn(&T) -> i64,
) -> Result<(Vec<T>, Vec<i64>, Vec<usize>)> {
    let text = read_text(path)?;
    let mut out = Vec::new();
    let mut lines = Vec::new();
    for row in rows(&text) {
        out.push(parse(&row)?);
        lines.push(row.line);
    }
    let times: Vec<i64> = out.iter().map(&time_of).collect();
    Ok((out, times, lines))
}

fn line_labels(lines: &[usize]) -> Vec<String> {
    lines.iter().map(|l| format!("line {l}")).collect()
}

/// Checks that timestamps strictly increase; the error names the source and both entries.
/// `labels[i]` says where entry `i` came from (e.g. `file:line`).
pub fn check_strictly_increasing(
    source_name: &str,
    times_ns: &[i64],
    labels: &[String],
) -> Result<()> {
    for i in 1..times_ns.len() {
        if times_ns[i] <= times_ns[i - 1] {
            let kind = if times_ns[i] == times_ns[i - 1] {
                "duplicated"
            } else {
                "non-monotonic"
            };
            return Err(DataError::Timestamps {
                source_name: source_name.to_string(),
                message: format!(
                    "{kind} timestamp at {}: {} ns follows {} ns at {}",
                    labels.get(i).map(String::as_str).unwrap_or("?"),
                    times_ns[i],
                    times_ns[i - 1],
                    labels.get(i - 1).map(String::as_str).unwrap_or("?"),
                ),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_parse_exactly() {
        assert_eq!(
            parse_seconds_to_nanos("1403715274.30214"),
            Some(1_403_715_274_302_140_000)
        );
        assert_eq!(
            parse_seconds_to_nanos("1305031102.175304"),
            Some(1_305_031_102_175_304_000)
        );
        assert_eq!(parse_seconds_to_nanos("0.5"), Some(500_000_000));
        assert_eq!(parse_seconds_to_nanos("-1.25"), Some(-1_250_000_000));
        assert_eq!(parse_seconds_to_nanos("1.0e-1"), Some(100_000_000));
        assert_eq!(parse_seconds_to_nanos("12"), Some(12_000_000_000));
        assert_eq!(parse_seconds_to_nanos("abc"), None);
        assert_eq!(parse_seconds_to_nanos("1.2.3"), None);
        assert_eq!(parse_seconds_to_nanos(""), None);
    }

    #[test]
    fn rows_skip_comments_and_split_both_separators() {
        let text = "# header\n\n1, 2 3\n% yaml\n4,5,6\n";
        let r: Vec<_> = rows(text).collect();
        assert_eq!(r.len(), 2);
        assert_eq!(r[0].line, 3);
        assert_eq!(r[0].fields, vec!["1", "2", "3"]);
        assert_eq!(r[1].line, 5);
    }

    #[test]
    fn nan_and_garbage_name_the_line() {
        let p = Path::new("x.csv");
        let r: Vec<_> = rows("1,nan\n2,zz\n").collect();
        let e = r[0].f64(p, 1).unwrap_err().to_string();
        assert!(e.contains("x.csv:1") && e.contains("not finite"), "{e}");
        let e = r[1].f64(p, 1).unwrap_err().to_string();
        assert!(e.contains("x.csv:2") && e.contains("not a number"), "{e}");
    }

    #[test]
    fn monotonic_check_reports_kind() {
        let labels: Vec<String> = (1..=3).map(|i| format!("f:{i}")).collect();
        let e = check_strictly_increasing("f", &[1, 2, 2], &labels)
            .unwrap_err()
            .to_string();
        assert!(e.contains("duplicated") && e.contains("f:3"), "{e}");
        let e = check_strictly_increasing("f", &[1, 3, 2], &labels)
            .unwrap_err()
            .to_string();
        assert!(e.contains("non-monotonic"), "{e}");
        assert!(check_strictly_increasing("f", &[1, 2, 3], &labels).is_ok());
    }
}
