//! Errors per test drive: the paper reports KITTI sequences 05, 07 and 10 one by one and their
//! average, so the study groups its held-out sequences by the drive they follow (a synthetic
//! drive shaped by a KITTI pose file belongs to that KITTI sequence, whatever its world seed;
//! random towns form one group) and sets the paper's averages beside the KITTI rows.

use super::StudyResult;
use super::verdicts::{PAPER_ROWS, PaperMetric};
use crate::analysis::report::Table;
use crate::model::Task;

/// Per held-out sequence, one value per model of a strategy (`None` where one is missing).
type PerSequence = Vec<Option<Vec<f64>>>;

/// The random towns' group name.
pub const TOWNS: &str = "held-out towns";

/// The drive `sequence` follows: `KITTI 07` for a synthetic drive on
/// `trajectory=.../07.txt`, [`TOWNS`] for the driving world's own routes, the sequence itself
/// otherwise (a real recording is its own drive).
pub fn drive_group(sequence: &str) -> String {
    let Some(query) = sequence.strip_prefix("synthetic:driving") else {
        return sequence.to_string();
    };
    let trajectory = query
        .trim_start_matches('?')
        .split('&')
        .find_map(|kv| kv.strip_prefix("trajectory="));
    match trajectory {
        Some(path) => {
            let stem = std::path::Path::new(path)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| path.to_string());
            format!("KITTI {stem}")
        }
        None => TOWNS.to_string(),
    }
}

/// A short name of `sequence` for captions: its drive group with the world seed (`KITTI 05,
/// world seed 201`, `town 101`), the sequence itself where it is no synthetic drive.
pub fn drive_label(sequence: &str) -> String {
    let group = drive_group(sequence);
    let seed = sequence
        .split_once('?')
        .and_then(|(_, q)| q.split('&').find_map(|kv| kv.strip_prefix("seed=")));
    match seed {
        Some(seed) if group == TOWNS => format!("town {seed}"),
        Some(seed) if is_kitti(&group) => format!("{group}, world seed {seed}"),
        _ => group,
    }
}

/// Whether `group` is a KITTI-shaped drive's.
pub fn is_kitti(group: &str) -> bool {
    group.starts_with("KITTI ")
}

impl StudyResult {
    /// The study's drive groups in first-appearance order, each with its sequences' indices.
    pub fn drive_groups(&self) -> Vec<(String, Vec<usize>)> {
        super::groups_in_order(self.config.sequences.iter().map(|s| drive_group(s)))
    }

    /// Per replica (training seed), the mean over the sequences `seqs` of `per_seq` (per
    /// sequence, one value per replica, from [`StudyResult::per_sequence`]); `None` where one
    /// is missing.
    fn replica_means(
        per_seq: &[Option<Vec<f64>>],
        replicas: usize,
        seqs: &[usize],
    ) -> Option<Vec<f64>> {
        (0..replicas)
            .map(|k| {
                let v = seqs
                    .iter()
                    .map(|&s| per_seq.get(s)?.as_ref().map(|m| m[k]))
                    .collect::<Option<Vec<f64>>>()?;
                Some(v.iter().sum::<f64>() / v.len() as f64)
            })
            .collect()
    }

    /// t_rel / r_rel per test set (clean, vision, all, the degradation types), drive group
    /// and strategy (columns; mean ± spread over training seeds where a strategy has several
    /// models), with a row for the mean over the KITTI drives (each drive weighs the same, as
    /// in the paper's averages) and the paper's row beside it. Odometry studies only.
    pub fn drive_table(&self) -> Table {
        let strategies = self.strategies();
        let mut header = vec!["test set".to_string(), "drive".to_string()];
        header.extend(strategies.iter().map(|(k, _)| k.clone()));
        let mut t = Table::new(&header.iter().map(|s| s.as_str()).collect::<Vec<_>>());
        if self.task == Task::Reloc {
            return t;
        }
        let (kitti, others): (Vec<_>, Vec<_>) = self
            .drive_groups()
            .into_iter()
            .partition(|(g, _)| is_kitti(g));
        let both = |value: &dyn Fn(PaperMetric) -> Option<(f64, Option<f64>)>| {
            format!(
                "{} / {}",
                super::fmt(value(PaperMetric::TRel), 2),
                super::fmt(value(PaperMetric::RRel), 2)
            )
        };
        for set in self
            .test_set_names()
            .iter()
            .filter(|s| !s.ends_with("@window"))
        {
            // Per strategy and metric, each sequence's values (one per replica), computed once
            // for every row of this test set.
            let per_seq: Vec<Vec<(PaperMetric, PerSequence)>> = strategies
                .iter()
                .map(|(_, m)| {
                    [PaperMetric::TRel, PaperMetric::RRel]
                        .into_iter()
                        .map(|metric| {
                            let v =
                                self.per_sequence(set, m, &|r, i| Self::paper_value(r, i, metric));
                            (metric, v)
                        })
                        .collect()
                })
                .collect();
            let values = |k: usize, metric: PaperMetric| -> &[Option<Vec<f64>>] {
                per_seq[k]
                    .iter()
                    .find(|(m, _)| *m == metric)
                    .map_or(&[], |(_, v)| v.as_slice())
            };
            let row = |drive: String, seqs: &[usize]| {
                let mut row = vec![set.clone(), drive];
                row.extend(strategies.iter().enumerate().map(|(k, (_, m))| {
                    both(&|metric| {
                        super::mean_std(&Self::replica_means(values(k, metric), m.len(), seqs)?)
                    })
                }));
                row
            };
            for (name, seqs) in &kitti {
                t.push(row(name.clone(), seqs));
            }
            if kitti.len() > 1 {
                // Each drive weighs the same: per replica, the mean of the drives' means.
                let names: Vec<&str> = kitti
                    .iter()
                    .filter_map(|(g, _)| g.strip_prefix("KITTI "))
                    .collect();
                let mut row = vec![set.clone(), format!("KITTI {} mean", names.join("/"))];
                row.extend(strategies.iter().enumerate().map(|(k, (_, m))| {
                    both(&|metric| {
                        let per_drive = kitti
                            .iter()
                            .map(|(_, seqs)| Self::replica_means(values(k, metric), m.len(), seqs))
                            .collect::<Option<Vec<Vec<f64>>>>()?;
                        let per_replica: Vec<f64> = (0..m.len())
                            .map(|k| {
                                per_drive.iter().map(|d| d[k]).sum::<f64>() / per_drive.len() as f64
                            })
                            .collect();
                        super::mean_std(&per_replica)
                    })
                }));
                t.push(row);
            }
            if !kitti.is_empty() {
                let paper = |metric: PaperMetric| {
                    PAPER_ROWS
                        .iter()
                        .find(|p| p.task == self.task && p.test_set == set && p.metric == metric)
                };
                if let Some(source) = paper(PaperMetric::TRel).map(|p| p.source) {
                    let value = |metric, kind: &str| {
                        paper(metric).and_then(|p| {
                            p.values.iter().find(|(k, _)| *k == kind).map(|(_, v)| *v)
                        })
                    };
                    let mut row = vec![set.clone(), format!("paper ({source})")];
                    row.extend(strategies.iter().map(|(kind, _)| {
                        match (
                            value(PaperMetric::TRel, kind),
                            value(PaperMetric::RRel, kind),
                        ) {
                            (None, None) => "-".to_string(),
                            (t, r) => format!(
                                "{} / {}",
                                t.map_or("-".into(), |v| format!("{v:.2}")),
                                r.map_or("-".into(), |v| format!("{v:.2}"))
                            ),
                        }
                    }));
                    t.push(row);
                }
            }
            for (name, seqs) in &others {
                t.push(row(name.clone(), seqs));
            }
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drives_group_by_their_kitti_pose_file() {
        assert_eq!(
            drive_group(
                "synthetic:driving?seed=202&trajectory=assets/kitti_poses/07.txt&frames=1101"
            ),
            "KITTI 07"
        );
        assert_eq!(
            drive_group("synthetic:driving?seed=101&frames=800&width=192&height=64"),
            TOWNS
        );
        assert_eq!(drive_group("data/kitti/05"), "data/kitti/05");
        assert_eq!(
            drive_label("synthetic:driving?seed=201&trajectory=assets/kitti_poses/05.txt"),
            "KITTI 05, world seed 201"
        );
        assert_eq!(
            drive_label("synthetic:driving?seed=101&frames=800"),
            "town 101"
        );
        assert_eq!(
            drive_group("synthetic:room?seed=1&take=100"),
            "synthetic:room?seed=1&take=100"
        );
    }
}
