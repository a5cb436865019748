//! Studies split across machines: the cells (seed x sequence x test set) are independent, so
//! shard `I/N` runs every N-th cell and writes them to `shard-I-of-N.json`; [`merge_shards`]
//! puts the shards' cells back in order and gives the same [`StudyResult`] as one unsharded
//! run, bit for bit (floats round-trip exactly through the JSON).

use super::{StudyConfig, StudyError, StudyModel, StudyResult, StudyRun, run_cells};
use crate::model::Task;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Shard `index` of `count` (1-based, as `--shard 2/8` and Slurm's `--array=1-8` count):
/// the cells `k` with `k % count == index - 1`, so every shard gets a mix of seeds,
/// sequences and test sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard, 1..=count.
    pub index: usize,
    /// Shards in all.
    pub count: usize,
}

impl Shard {
    /// Whether cell `k` belongs to this shard.
    pub fn owns(&self, k: usize) -> bool {
        k % self.count == self.index - 1
    }

    /// The shard's file name in a study's output folder.
    pub fn file_name(&self) -> String {
        format!("shard-{}-of-{}.json", self.index, self.count)
    }
}

impl std::str::FromStr for Shard {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("shard {s:?}: expected I/N with 1 <= I <= N, e.g. 2/8");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            i.trim().parse::<usize>().map_err(|_| bad())?,
            n.trim().parse::<usize>().map_err(|_| bad())?,
        );
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// One shard's cells with everything the merge checks them against.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StudyShard {
    /// Which shard.
    pub shard: Shard,
    /// The whole study's settings (every shard of a study has the same).
    pub config: StudyConfig,
    /// Cells in the whole study.
    pub cells: usize,
    /// The task.
    pub task: Task,
    /// The models (with their weights' hashes).
    pub models: Vec<StudyModel>,
    /// This shard's runs with their cell indices, in cell order.
    pub runs: Vec<(usize, StudyRun)>,
    /// Tool version.
    pub tool_version: String,
}

impl StudyShard {
    /// Runs shard `shard` of the study `cfg`; `progress(done, total, label)` after each run.
    pub fn run(
        cfg: &StudyConfig,
        shard: Shard,
        progress: impl FnMut(usize, usize, &str),
    ) -> Result<Self, StudyError> {
        let cells = run_cells(cfg, |k| shard.owns(k), progress)?;
        Ok(Self {
            shard,
            config: cfg.clone(),
            cells: super::cell_count(cfg),
            task: cells.task,
            models: cells.models,
            runs: cells.runs,
            tool_version: env!("CARGO_PKG_VERSION").into(),
        })
    }

    /// Writes `dir/shard-I-of-N.json` (via a temporary file); returns its path.
    pub fn write(&self, dir: &Path) -> Result<PathBuf, StudyError> {
        let err = |path: &Path| {
            let path = path.to_path_buf();
            move |source| StudyError::Write { path, source }
        };
        std::fs::create_dir_all(dir).map_err(err(dir))?;
        let path = dir.join(self.shard.file_name());
        // Plain data: serialising it cannot fail.
        let json = serde_json::to_string(self).unwrap_or_default();
        crate::atomic_file::write_bytes(&path, json.as_bytes()).map_err(err(&path))?;
        Ok(path)
    }

    /// Reads a shard file.
    pub fn read(path: &Path) -> Result<Self, StudyError> {
        read_json(path, "a study shard")
    }
}

impl StudyResult {
    /// Reads a study's `study.json` (to render its tables and figures again).
    pub fn read(path: &Path) -> Result<Self, StudyError> {
        read_json(path, "a study.json")
    }
}

/// Reads `path` as JSON of `T`; an error names the file and says it is not `what`.
fn read_json<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<T, StudyError> {
    let text = std::fs::read_to_string(path).map_err(|source| StudyError::Read {
        path: path.to_path_buf(),
        message: source.to_string(),
    })?;
    serde_json::from_str(&text).map_err(|e| StudyError::Read {
        path: path.to_path_buf(),
        message: format!("not {what}: {e}"),
    })
}

/// Whether two values serialise alike.
fn same<T: Serialize>(a: &T, b: &T) -> bool {
    serde_json::to_string(a).ok() == serde_json::to_string(b).ok()
}

/// The shards `paths` of one study, checked and merged into its result: the same settings,
/// models and tool version in every shard, every shard of `1..=N` exactly once, every cell
/// exactly once.
pub fn merge_shards(paths: &[PathBuf]) -> Result<StudyResult, StudyError> {
    let first_path = paths
        .first()
        .ok_or_else(|| StudyError::Config("study merge needs the shard files".into()))?;
    let shards = paths
        .iter()
        .map(|p| StudyShard::read(p).map(|s| (p, s)))
        .collect::<Result<Vec<_>, _>>()?;
    let (_, first) = &shards[0];
    let count = first.shard.count;
    let mut seen: Vec<Option<&PathBuf>> = vec![None; count];
    for (path, s) in &shards {
        let differs = |what: &str| {
            StudyError::Config(format!(
                "{} and {}: different {what}: shards of different studies",
                first_path.display(),
                path.display()
            ))
        };
        if !same(&s.config, &first.config) || s.cells != first.cells {
            return Err(differs("settings"));
        }
        if !same(&s.models, &first.models) {
            return Err(differs("models (names or weights)"));
        }
        if s.tool_version != first.tool_version {
            return Err(differs("tool versions"));
        }
        if s.shard.count != count {
            return Err(StudyError::Config(format!(
                "{} is shard {} but {} is shard {}: the shards split the study differently",
                path.display(),
                s.shard,
                first_path.display(),
                first.shard
            )));
        }
        match seen[s.shard.index - 1] {
            Some(other) => {
                return Err(StudyError::Config(format!(
                    "{} and {} are both shard {}",
                    other.display(),
                    path.display(),
                    s.shard
                )));
            }
            None => seen[s.shard.index - 1] = Some(path),
        }
    }
    let missing: Vec<String> = seen
        .iter()
        .enumerate()
        .filter(|(_, p)| p.is_none())
        .map(|(i, _)| format!("{}/{count}", i + 1))
        .collect();
    if !missing.is_empty() {
        return Err(StudyError::Config(format!(
            "missing shard{} {} of the study (given: {})",
            if missing.len() > 1 { "s" } else { "" },
            missing.join(", "),
            paths
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    let mut cells: Vec<Option<StudyRun>> = vec![None; first.cells];
    for (path, s) in &shards {
        for (k, run) in &s.runs {
            let slot = cells
                .get_mut(*k)
                .filter(|_| s.shard.owns(*k))
                .ok_or_else(|| {
                    StudyError::Config(format!(
                        "{}: cell {k} does not belong to shard {}",
                        path.display(),
                        s.shard
                    ))
                })?;
            if slot.replace(run.clone()).is_some() {
                return Err(StudyError::Config(format!(
                    "{}: cell {k} appears twice",
                    path.display()
                )));
            }
        }
    }
    let runs = cells
        .into_iter()
        .enumerate()
        .map(|(k, c)| {
            c.ok_or_else(|| {
                StudyError::Config(format!(
                    "cell {k} is in none of the shards (shard {} stopped early?)",
                    Shard {
                        index: k % count + 1,
                        count
                    }
                ))
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let (_, first) = shards
        .into_iter()
        .next()
        .ok_or_else(|| StudyError::Config("study merge needs the shard files".into()))?;
    Ok(StudyResult {
        config: first.config,
        task: first.task,
        models: first.models,
        runs,
        tool_version: first.tool_version,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_one_based_and_split_cells_round_robin() {
        let s: Shard = "2/3".parse().unwrap();
        assert_eq!(s, Shard { index: 2, count: 3 });
        assert_eq!((0..7).filter(|&k| s.owns(k)).collect::<Vec<_>>(), [1, 4]);
        for bad in ["0/3", "4/3", "2", "a/b", "1/0"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
        assert_eq!(s.file_name(), "shard-2-of-3.json");
    }
}
