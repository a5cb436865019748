//! `selectfusion study` end to end on a short held-out drive: runs per seed and test set,
//! spreads over seeds, the mask response window, the three output files, and determinism.

use selectfusion::degrade::{Degradation, Preset};
use selectfusion::study::{StudyConfig, TestSet, run_study};
use std::path::PathBuf;

fn config() -> StudyConfig {
    let models = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/models");
    StudyConfig {
        models: ["vio-vision", "vio-hard"]
            .iter()
            .map(|m| models.join(format!("{m}.safetensors")))
            .collect(),
        sequences: vec!["synthetic:driving?seed=103&frames=60&width=192&height=64&lidar=0".into()],
        seeds: vec![0, 1],
        test_sets: vec![
            TestSet::Preset(Preset::Clean),
            TestSet::Preset(Preset::Single(Degradation::MissingImage)),
            TestSet::Window(Degradation::MissingImage),
        ],
        kitti_lengths_m: Some(vec![10.0, 20.0, 40.0]),
        open: Default::default(),
        device: Default::default(),
    }
}

#[test]
#[ignore = "slow tier (several seconds): .ci/test runs it"]
fn study_writes_the_paper_tables_with_spreads_and_mask_response() {
    let cfg = config();
    let result = run_study(&cfg, |_, _, _| {}).unwrap();
    assert_eq!(result.runs.len(), 2 * 3);
    assert_eq!(result.task, selectfusion::model::Task::Vio);
    assert_eq!(result.models[1].model.kind.name(), "hard");
    assert_eq!(result.models[1].model.hash.len(), 16);

    // Errors: one row per non-window set; two seeds give mean ± std.
    let errors = result.error_table();
    assert_eq!(errors.rows.len(), 2);
    assert_eq!(
        errors.header,
        vec![
            "test set",
            "vio-vision",
            "vio-hard",
            "zero-motion",
            "constant-velocity"
        ]
    );
    assert!(errors.rows[0][1].contains('±'), "{:?}", errors.rows[0]);

    // The vision-only model is unaffected by nothing but the images: its clean errors do not
    // depend on the seed (no noise), so the spread is zero.
    assert!(errors.rows[0][1].contains("± 0.00"), "{:?}", errors.rows[0]);

    // Missing images at 30%: the hard model's rates on degraded pairs are reported.
    let sel = result.selection_table();
    assert_eq!(sel.rows.len(), 1);
    assert_eq!(sel.rows[0][0], "missing-image");
    assert_eq!(sel.rows[0][1], "vio-hard");

    // The window covers frames 24..=36, i.e. pairs 23..=35.
    let window_runs: Vec<_> = result
        .runs
        .iter()
        .filter(|r| r.test_set == "missing-image@window")
        .collect();
    assert_eq!(window_runs.len(), 2);
    for r in &window_runs {
        let resp = &r.models[1].response;
        assert_eq!(resp.len(), 1);
        assert_eq!(resp[0].window, [23, 35]);
        assert_eq!(resp[0].modalities, vec!["visual", "inertial"]);
        assert!(
            r.models[0].response.is_empty(),
            "single-modality models have no masks"
        );
    }
    let response = result.response_table();
    assert_eq!(response.rows.len(), 2, "one row per modality of vio-hard");
    assert!(response.rows.iter().all(|r| r[7].ends_with("/2")));

    // Files.
    let dir = tempfile::tempdir().unwrap();
    let [md, csv, json] = result.write(dir.path()).unwrap();
    let md = std::fs::read_to_string(md).unwrap();
    for section in [
        "## t_rel (%) / r_rel",
        "## ATE RMSE",
        "## Selection rate per degradation",
        "## Selection rate against motion",
        "## Mask response",
        "## Runs",
    ] {
        assert!(md.contains(section), "{section}");
    }
    let csv = std::fs::read_to_string(csv).unwrap();
    assert!(csv.starts_with("seed,sequence,test_set,model,metric,value\n"));
    assert!(
        csv.contains(",missing-image@window,vio-hard,onset_pairs.inertial,")
            || csv.contains(",missing-image@window,vio-hard,offset_pairs.inertial,")
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    assert_eq!(v["runs"].as_array().unwrap().len(), 6);
    assert_eq!(v["config"]["seeds"], serde_json::json!([0, 1]));

    // Same seeds, same study.
    let again = run_study(&cfg, |_, _, _| {}).unwrap();
    assert_eq!(again.markdown(), result.markdown());
}

/// `evaluate --trajectories`: the run's trajectories written as TUM files and read back give the
/// metrics the run reported (the files hold what was measured), with one pose per frame.
#[test]
fn run_trajectories_round_trip_through_tum_with_the_reported_metrics() {
    use selectfusion::analysis::{model_metrics, run_trajectories, trajectory_metrics};
    use selectfusion::eval::{KittiConfig, TrajectoryFormat, read_trajectory, write_trajectory};
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/models/vio-imu.safetensors");
    // The same model twice: equal names get their list position appended.
    let mut runners: Vec<_> = (0..2)
        .map(|_| selectfusion::pipeline::ModelRunner::load(&path, 0).unwrap())
        .collect();
    let seq = selectfusion::data::open_sequence(
        "synthetic:driving?seed=103&frames=60&width=192&height=64&lidar=0",
        &Default::default(),
    )
    .unwrap();
    let results = selectfusion::pipeline::run(
        seq.as_ref(),
        &mut runners,
        selectfusion::degrade::DegradeConfig::clean(0),
        |_| {},
    )
    .unwrap();
    let trajectories = run_trajectories(&results, &runners);
    let names: Vec<&str> = trajectories.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["groundtruth", "vio-imu-0", "vio-imu-1"]);
    let dir = tempfile::tempdir().unwrap();
    let mut back = Vec::new();
    for (name, traj) in &trajectories {
        assert_eq!(traj.len(), 60, "{name}: one pose per frame");
        let file = dir.path().join(format!("{name}.tum"));
        write_trajectory(&file, traj, TrajectoryFormat::Tum).unwrap();
        let read = read_trajectory(&file, TrajectoryFormat::Tum, None).unwrap();
        assert_eq!(read.times_ns, traj.times_ns, "{name}: timestamps survive");
        back.push(read);
    }
    let times = back[0].times_ns.as_ref().unwrap();
    assert!(times.windows(2).all(|w| w[1] > w[0]));
    assert_eq!(
        back[1].poses[0], back[0].poses[0],
        "estimates start at the ground truth"
    );
    let kitti = KittiConfig {
        lengths_m: vec![10.0, 20.0, 40.0],
        ..Default::default()
    };
    let reported = model_metrics(&results, &runners, &kitti);
    let (t, r, a) = trajectory_metrics(&back[0].poses, &back[1].poses, &kitti);
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-6 * y.abs().max(1.0);
    assert!(
        close(t.unwrap(), reported[0].t_rel_percent().unwrap()),
        "t_rel {t:?}"
    );
    assert!(
        close(r.unwrap(), reported[0].r_rel_deg_per_100m().unwrap()),
        "r_rel {r:?}"
    );
    assert!(close(a, reported[0].ate_m().unwrap()), "ATE {a}");
}

/// `study --shard I/N` then `study merge`: the same three files as one unsharded run, byte for
/// byte; a missing, repeated or foreign shard is refused with the file named.
#[test]
fn sharded_study_merges_into_the_unsharded_files_bit_for_bit() {
    use selectfusion::study::{Shard, StudyShard, merge_shards};
    let mut cfg = config();
    cfg.test_sets.truncate(2);
    let whole = tempfile::tempdir().unwrap();
    let result = run_study(&cfg, |_, _, _| {}).unwrap();
    result.write(whole.path()).unwrap();
    // study.json renders the same tables again (`study render`).
    let read = selectfusion::study::StudyResult::read(&whole.path().join("study.json")).unwrap();
    assert_eq!(
        read.markdown(),
        std::fs::read_to_string(whole.path().join("study.md")).unwrap()
    );
    let shards = tempfile::tempdir().unwrap();
    let paths: Vec<_> = (1..=3)
        .map(|index| {
            let part = StudyShard::run(&cfg, Shard { index, count: 3 }, |_, _, _| {}).unwrap();
            assert_eq!(part.cells, 4);
            part.write(shards.path()).unwrap()
        })
        .collect();
    // Shard 3 of 3 owns cell 2 only.
    assert_eq!(StudyShard::read(&paths[2]).unwrap().runs.len(), 1);
    let merged = tempfile::tempdir().unwrap();
    // In any order.
    let shuffled = vec![paths[2].clone(), paths[0].clone(), paths[1].clone()];
    merge_shards(&shuffled)
        .unwrap()
        .write(merged.path())
        .unwrap();
    for f in ["study.md", "study.csv", "study.json"] {
        assert!(
            std::fs::read(whole.path().join(f)).unwrap()
                == std::fs::read(merged.path().join(f)).unwrap(),
            "{f} differs"
        );
    }
    let err = merge_shards(&paths[..2]).unwrap_err().to_string();
    assert!(err.contains("missing shard 3/3"), "{err}");
    let err = merge_shards(&[paths[0].clone(), paths[0].clone(), paths[1].clone()])
        .unwrap_err()
        .to_string();
    assert!(err.contains("are both shard 1/3"), "{err}");
    let mut other = cfg.clone();
    other.seeds = vec![5, 6];
    let foreign = StudyShard::run(&other, Shard { index: 3, count: 3 }, |_, _, _| {})
        .unwrap()
        .write(&shards.path().join("other"))
        .unwrap();
    let err = merge_shards(&[paths[0].clone(), paths[1].clone(), foreign])
        .unwrap_err()
        .to_string();
    assert!(err.contains("different settings"), "{err}");
    let not_json = shards.path().join("broken.json");
    std::fs::write(&not_json, "{").unwrap();
    let err = merge_shards(&[not_json]).unwrap_err().to_string();
    assert!(
        err.contains("broken.json") && err.contains("not a study shard"),
        "{err}"
    );
}

/// The verdict table: the paper's orderings between the study's strategies, each with an
/// interval whose side decides the outcome; under three held-out sequences, no interval.
#[test]
fn verdicts_test_the_papers_orderings_with_bootstrap_intervals() {
    use selectfusion::study::verdicts::Outcome;
    let mut cfg = config();
    cfg.sequences = (103..106)
        .map(|s| format!("synthetic:driving?seed={s}&frames=60&width=192&height=64&lidar=0"))
        .collect();
    cfg.seeds = vec![0];
    cfg.test_sets.truncate(2);
    let result = run_study(&cfg, |_, _, _| {}).unwrap();
    assert_eq!(
        result.strategies(),
        vec![
            ("vision".to_string(), vec![0]),
            ("hard".to_string(), vec![1])
        ]
    );
    let verdicts = result.verdicts();
    let claims: Vec<(&str, &str)> = verdicts
        .iter()
        .map(|v| (v.test_set.as_str(), v.claim.as_str()))
        .collect();
    for want in [
        ("clean", "hard < vision in t_rel"),
        ("clean", "hard < vision in r_rel"),
        ("clean", "hard < vision in ATE"),
        ("missing-image", "hard < vision in t_rel"),
        (
            "missing-image",
            "inertial share > 90% on pairs with a missing image",
        ),
    ] {
        assert!(claims.contains(&want), "{want:?} not in {claims:?}");
    }
    // No direct or soft model here: no claim about them.
    assert!(
        claims
            .iter()
            .all(|(_, c)| !c.contains("direct") && !c.contains("soft"))
    );
    for v in &verdicts {
        // Correlations need enough motion per run; the rest has an interval from 3 sequences.
        if v.claim.contains("Pearson") && v.interval.is_none() {
            assert_eq!(v.outcome, Outcome::TooFewRuns);
            continue;
        }
        let i = v
            .interval
            .unwrap_or_else(|| panic!("{}: no interval from 3 runs", v.claim));
        assert!(i.lo <= i.estimate && i.estimate <= i.hi, "{v:?}");
        if v.claim.contains(" < ") && v.claim.contains(" in ") {
            let expected = if i.hi < 0.0 {
                Outcome::Holds
            } else if i.lo > 0.0 {
                Outcome::DoesNotHold
            } else {
                Outcome::Undecided
            };
            assert_eq!(v.outcome, expected, "{v:?}");
            assert_eq!(v.support, "3 sequences x 1/1 models");
        }
    }
    assert!(
        result
            .markdown()
            .contains("## Verdicts on the paper's claims")
    );
    // Strategies are paired by sequence: vio-vision without t_rel on the first sequence and
    // vio-hard without it on the second leave one sequence both have, too few for an interval.
    let mut holes = result.clone();
    for (seq, model) in [(0, 0), (1, 1)] {
        let spec = holes.config.sequences[seq].clone();
        for run in holes.runs.iter_mut().filter(|r| r.sequence == spec) {
            if let selectfusion::analysis::TaskErrors::Odometry { t_rel_percent, .. } =
                &mut run.models[model].metrics.errors
            {
                *t_rel_percent = None;
            }
        }
    }
    let v = holes
        .verdicts()
        .into_iter()
        .find(|v| v.test_set == "clean" && v.claim == "hard < vision in t_rel")
        .unwrap();
    assert_eq!(v.support, "1 sequences x 1/1 models");
    assert_eq!(v.outcome, Outcome::TooFewRuns);
    // Two sequences, however many seeds: every verdict undecided for want of sequences.
    cfg.sequences.truncate(2);
    cfg.seeds = vec![0, 1];
    let two = run_study(&cfg, |_, _, _| {}).unwrap();
    assert!(
        two.verdicts()
            .iter()
            .all(|v| v.outcome == Outcome::TooFewRuns && v.interval.is_none())
    );
}

/// The study's figures: each decodes as a PNG of the stated size and is not blank (its plotted
/// lines and labels cover part of it in several colours).
#[test]
fn study_figures_decode_and_are_not_blank() {
    let mut cfg = config();
    cfg.models.insert(
        1,
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/models/vio-soft.safetensors"),
    );
    cfg.seeds = vec![0];
    cfg.test_sets.truncate(2);
    let result = run_study(&cfg, |_, _, _| {}).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let written = result.write_figures(dir.path()).unwrap();
    let names: Vec<String> = written
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "segment_errors.png",
            "rates_vs_motion.png",
            "rates_by_degradation.png",
            "trajectories.png"
        ]
    );
    for path in &written {
        let img = image::open(path)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
            .to_rgb8();
        assert!(
            img.width() >= 800 && img.height() >= 500,
            "{}",
            path.display()
        );
        let pixels = img.pixels().count();
        let inked = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        let colours: std::collections::BTreeSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
        assert!(
            inked * 50 > pixels && colours.len() > 10,
            "{}: {inked} of {pixels} pixels drawn, {} colours",
            path.display(),
            colours.len()
        );
    }
    // Only the clean runs keep trajectories for the figure.
    for r in &result.runs {
        assert_eq!(
            r.ground_truth_xy.is_empty(),
            r.test_set != "clean",
            "{}",
            r.test_set
        );
    }
}

#[test]
#[ignore = "slow tier (several seconds): .ci/test runs it"]
fn drive_table_groups_kitti_shapes_and_sets_the_paper_beside() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let kitti = |seq: &str, seed: u64| {
        format!(
            "synthetic:driving?seed={seed}&trajectory={}/assets/kitti_poses/{seq}.txt&frames=100&width=192&height=64&lidar=0",
            root.display()
        )
    };
    let mut cfg = config();
    cfg.models = ["vio-direct", "vio-direct-seed1", "vio-hard"]
        .iter()
        .map(|m| root.join(format!("assets/models/{m}.safetensors")))
        .collect();
    cfg.sequences = vec![
        kitti("07", 201),
        kitti("07", 202),
        kitti("10", 201),
        "synthetic:driving?seed=103&frames=60&width=192&height=64&lidar=0".into(),
    ];
    cfg.seeds = vec![0];
    // Segments that fit the first 100 frames of KITTI 07 (about 50 m).
    cfg.kitti_lengths_m = Some(vec![10.0, 20.0]);
    cfg.test_sets = vec![TestSet::Preset(Preset::Clean)];
    let result = run_study(&cfg, |_, _, _| {}).unwrap();
    let t = result.drive_table();
    assert_eq!(t.header, vec!["test set", "drive", "direct", "hard"]);
    let drives: Vec<&str> = t.rows.iter().map(|r| r[1].as_str()).collect();
    assert_eq!(
        drives,
        vec![
            "KITTI 07",
            "KITTI 10",
            "KITTI 07/10 mean",
            "paper (KITTI raw 05/07/10)",
            "held-out towns"
        ]
    );
    // The paper's clean KITTI raw averages (PAPER.md section 5).
    assert_eq!(t.rows[3][2], "3.45 / 1.69");
    assert_eq!(t.rows[3][3], "3.02 / 1.42");
    // Two direct replicas: a spread over training seeds; one hard model: none.
    assert!(t.rows[0][2].contains('±'), "{:?}", t.rows[0]);
    assert!(!t.rows[0][3].contains('±'), "{:?}", t.rows[0]);
    // KITTI 07 is the mean over its two world seeds; the mean row weighs 07 and 10 alike.
    let t_rel = |seq: usize| {
        result.runs[seq].models[2]
            .metrics
            .t_rel_percent()
            .expect("t_rel")
    };
    let hard_07 = (t_rel(0) + t_rel(1)) / 2.0;
    let hard_mean = (hard_07 + t_rel(2)) / 2.0;
    let first = |cell: &str| cell.split(" / ").next().unwrap().parse::<f64>().unwrap();
    assert!(
        (first(&t.rows[0][3]) - hard_07).abs() < 0.006,
        "{:?}",
        t.rows[0]
    );
    assert!(
        (first(&t.rows[2][3]) - hard_mean).abs() < 0.006,
        "{:?}",
        t.rows[2]
    );
    assert!(result.markdown().contains("per test drive"));
}

/// The protocol's targets of the committed KITTI-shaped VIO study: each status follows from
/// its interval and bound, and the study of towns has none.
#[test]
fn protocol_targets_follow_their_intervals() {
    use selectfusion::study::StudyResult;
    use selectfusion::study::verdicts::TargetStatus;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let kitti = StudyResult::read(&root.join("recordings/study-vio/study.json")).unwrap();
    let targets = kitti.targets();
    assert_eq!(targets.len(), 11, "{targets:#?}");
    for t in &targets {
        let i = t.interval.expect("nine drives: an interval");
        assert!(i.lo <= i.estimate && i.estimate <= i.hi, "{t:?}");
        let (below, bound) = match t.target.as_str() {
            "hard t_rel < 5%" => (true, 5.0),
            "hard r_rel < 2 deg / 100 m" => (true, 2.0),
            s if s.starts_with("hard: inertial share") => (false, 0.9),
            s if s.contains("not above 0") => {
                // Reached unless the whole interval lies above zero.
                let want = if i.lo > 0.0 {
                    TargetStatus::NotReached
                } else {
                    TargetStatus::Reached
                };
                assert_eq!(t.status, want, "{t:?}");
                continue;
            }
            _ => (true, 0.0),
        };
        let want = match (below, i.lo > bound, i.hi < bound) {
            (true, _, true) | (false, true, _) => TargetStatus::Reached,
            (true, true, _) | (false, _, true) => TargetStatus::NotReached,
            _ => TargetStatus::Undecided,
        };
        assert_eq!(t.status, want, "{t:?}");
    }
    let towns = StudyResult::read(&root.join("recordings/verdicts-vio/study.json")).unwrap();
    assert!(!towns.markdown().contains("## The protocol's targets"));
    assert!(kitti.markdown().contains("## The protocol's targets"));
}
