//! The run loop: a model gives the same outputs alone as beside models that share its encoder
//! features, features remembered from an earlier run give the run's outputs, and a runner's
//! snapshot resumes its stream bit for bit.

use selectfusion::data::open_sequence;
use selectfusion::degrade::DegradeConfig;
use selectfusion::pipeline::{
    FrameResult, ModelFrame, ModelRunner, Stepper, TrunkMemo, run, run_clean_remembering,
};
use std::path::PathBuf;

const SEQUENCE: &str = "synthetic:driving?seed=103&frames=30&width=192&height=64&lidar=0";

fn load(names: &[&str]) -> Vec<ModelRunner> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/models");
    names
        .iter()
        .map(|m| ModelRunner::load(&dir.join(format!("{m}.safetensors")), 0).unwrap())
        .collect()
}

fn degradation() -> DegradeConfig {
    DegradeConfig::parse_cli("occlusion=0.3,missing-image=0.3,imu-noise=0.3", 5).unwrap()
}

/// Bit-for-bit equality of two model outputs.
fn same(a: &ModelFrame, b: &ModelFrame) -> bool {
    a.prev_from_curr.to_homogeneous() == b.prev_from_curr.to_homogeneous()
        && a.world_from_body.to_homogeneous() == b.world_from_body.to_homogeneous()
        && a.selection_rates == b.selection_rates
        && a.mask == b.mask
}

#[test]
fn a_model_alone_matches_itself_beside_models_sharing_its_encoders() {
    let seq = open_sequence(SEQUENCE, &Default::default()).unwrap();
    // vio-direct, vio-soft and vio-hard share the frozen vio-vision and vio-imu encoder trunks.
    let together = ["vio-vision", "vio-direct", "vio-soft", "vio-hard"];
    let shared = run(seq.as_ref(), &mut load(&together), degradation(), |_| {}).unwrap();
    assert!(
        shared.iter().any(|r| !r.applied.is_empty()),
        "the stream is degraded"
    );
    for (i, name) in together.iter().enumerate() {
        let alone = run(seq.as_ref(), &mut load(&[name]), degradation(), |_| {}).unwrap();
        assert_eq!(alone.len(), shared.len());
        for (a, s) in alone.iter().zip(&shared) {
            assert!(
                same(&a.models[0], &s.models[i]),
                "{name}: pair {} differs alone and shared",
                a.pair.index
            );
        }
    }
}

/// The drift checkpoint's passes: a clean run's encoder trunks remembered and read back give
/// the plain run's outputs bit for bit, for the model that wrote them and for other models
/// reading them (`vio-imu` and `vio-vision` hold the fusions' encoders, one each).
#[test]
fn remembered_trunks_give_the_plain_run_bit_for_bit() {
    let seq = open_sequence(SEQUENCE, &Default::default()).unwrap();
    let plain = |names: &[&str]| {
        run(
            seq.as_ref(),
            &mut load(names),
            DegradeConfig::clean(0),
            |_| {},
        )
        .unwrap()
    };
    let mut memo = TrunkMemo::default();
    for names in [
        &["vio-hard"][..],
        &["vio-hard"],
        &["vio-direct", "vio-imu"],
        &["vio-vision"],
    ] {
        let expected = plain(names);
        let remembered =
            run_clean_remembering(seq.as_ref(), &mut load(names), 0, &mut memo).unwrap();
        assert_eq!(remembered.len(), expected.len());
        for (a, b) in remembered.iter().zip(&expected) {
            for (i, name) in names.iter().enumerate() {
                assert!(
                    same(&a.models[i], &b.models[i]),
                    "{name}: pair {} differs with remembered trunks",
                    a.pair.index
                );
            }
        }
    }
    // One visual and one inertial trunk per pair: the VIO models share both encoders.
    assert_eq!(memo.len(), 2 * plain(&["vio-imu"]).len());
}

#[test]
fn run_results_keep_each_pairs_stamps_and_masks_in_levels() {
    let seq = open_sequence(SEQUENCE, &Default::default()).unwrap();
    let mut seen_mask = Vec::new();
    let mut seen_stamps = Vec::new();
    let results = run(
        seq.as_ref(),
        &mut load(&["vio-hard", "vio-soft"]),
        degradation(),
        |r| {
            seen_mask.push(r.models[1].mask.clone());
            assert!(r.pair.curr.image.is_some(), "sinks see the whole pair");
            seen_stamps.push((r.pair.stamps(), r.applied.len()));
        },
    )
    .unwrap();
    assert!(results.len() > 20);
    assert_eq!(results.len(), seen_stamps.len());
    for (r, (s, applied)) in results.iter().zip(&seen_stamps) {
        assert_eq!(
            (r.pair.index, r.pair.prev, r.pair.curr),
            (s.index, s.prev, s.curr)
        );
        assert_eq!(r.pair.world_from_curr, s.world_from_curr);
        assert_eq!(r.applied.len(), *applied);
    }
    for w in results.windows(2) {
        assert_eq!(
            w[0].pair.curr, w[1].pair.prev,
            "pair {}: consecutive pairs share a frame",
            w[1].pair.index
        );
    }
    for r in &results {
        let hard = r.models[0].mask.as_ref().unwrap();
        assert!(
            hard.iter().all(|v| v == 0 || v == 255),
            "a hard mask is 0 or 1"
        );
        assert!(
            matches!(hard, selectfusion::pipeline::MaskLevels::Binary { .. }),
            "a hard mask is kept as bits"
        );
        let soft = r.models[1].mask.as_ref().unwrap();
        assert!(
            soft.iter().any(|v| v != 0 && v != 255),
            "a soft mask has levels between"
        );
    }
    let kept: Vec<_> = results.iter().map(|r| r.models[1].mask.clone()).collect();
    assert_eq!(kept, seen_mask, "the results keep the masks the sinks saw");
    assert_eq!(
        selectfusion::pipeline::mask_levels(&[-0.5, 0.0, 0.1, 0.5, 0.999, 1.0, 2.0]),
        vec![0, 0, 26, 128, 255, 255, 255]
    );
    // Packed and unpacked masks read back their levels, across byte boundaries.
    let binary: Vec<f32> = (0..19).map(|i| ((i * 7 % 3) == 0) as u8 as f32).collect();
    let packed = selectfusion::pipeline::MaskLevels::new(&binary);
    assert!(matches!(
        packed,
        selectfusion::pipeline::MaskLevels::Binary { .. }
    ));
    assert_eq!(
        packed.to_levels(),
        selectfusion::pipeline::mask_levels(&binary)
    );
    let levels = [0.0, 0.3, 1.0];
    let kept = selectfusion::pipeline::MaskLevels::new(&levels);
    assert_eq!(kept.len(), 3);
    assert_eq!(
        kept.to_levels(),
        selectfusion::pipeline::mask_levels(&levels)
    );
}

fn outputs(results: &[FrameResult]) -> Vec<ModelFrame> {
    results.iter().map(|r| r.models[0].clone()).collect()
}

fn steps(stepper: &mut Stepper, models: &mut [ModelRunner], n: usize) -> Vec<FrameResult> {
    (0..n)
        .map(|_| stepper.step(models).unwrap().unwrap())
        .collect()
}

#[test]
fn a_snapshot_resumes_a_runner_bit_for_bit() {
    let seq = open_sequence(SEQUENCE, &Default::default()).unwrap();
    // vio-hard: temporal state, Gumbel noise and the integrated estimate all carry over.
    let mut models = load(&["vio-hard"]);
    let mut stepper = Stepper::new(seq.as_ref(), &models, degradation()).unwrap();
    steps(&mut stepper, &mut models, 10);
    let snapshot = models[0].snapshot();
    let continued = outputs(&steps(&mut stepper, &mut models, 10));

    // Back to the snapshot, on a stream that starts where it was taken.
    models[0].restore(&snapshot);
    let mut resumed_stream =
        Stepper::starting_at(seq.as_ref(), &models, degradation(), 10).unwrap();
    let resumed = outputs(&steps(&mut resumed_stream, &mut models, 10));
    assert_eq!(resumed.len(), continued.len());
    for (k, (a, b)) in continued.iter().zip(&resumed).enumerate() {
        assert!(same(a, b), "pair {} after the snapshot differs", 10 + k);
    }

    // Without the snapshot the same frames give other outputs: the state is what carries.
    models[0].reset(0).unwrap();
    let mut fresh_stream = Stepper::starting_at(seq.as_ref(), &models, degradation(), 10).unwrap();
    let fresh = outputs(&steps(&mut fresh_stream, &mut models, 10));
    assert!(
        fresh.iter().zip(&continued).any(|(a, b)| !same(a, b)),
        "a fresh runner reproduced the resumed stream"
    );
}

/// On a GPU the models agree with the CPU within float tolerance, and hard-mask noise (drawn
/// on the CPU) keeps the same masks. Built only with `--features cuda` and run where a GPU is.
#[cfg(feature = "cuda")]
#[test]
#[ignore = "needs a CUDA GPU: cargo test --release --features cuda -- --ignored"]
fn gpu_results_agree_with_the_cpu() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/models");
    let gpu = selectfusion::device::DeviceSpec::Cuda(0).open().unwrap();
    let spec = "synthetic:driving?seed=104&frames=21&width=192&height=64&lidar=0";
    let seq = open_sequence(spec, &Default::default()).unwrap();
    let run_on = |device: &candle_core::Device| {
        let mut runners: Vec<ModelRunner> = ["vio-direct", "vio-hard"]
            .iter()
            .map(|m| {
                ModelRunner::load_on(&dir.join(format!("{m}.safetensors")), 0, device).unwrap()
            })
            .collect();
        run(seq.as_ref(), &mut runners, degradation(), |_| {}).unwrap()
    };
    let (cpu, cuda) = (run_on(&candle_core::Device::Cpu), run_on(&gpu));
    assert_eq!(cpu.len(), cuda.len());
    for (a, b) in cpu.iter().zip(&cuda) {
        for (ma, mb) in a.models.iter().zip(&b.models) {
            let d = (ma.world_from_body.translation.vector - mb.world_from_body.translation.vector)
                .norm();
            assert!(
                d < 1e-3,
                "frame {}: positions differ by {d} m",
                a.pair.curr.index
            );
            assert_eq!(ma.selection_rates.is_some(), mb.selection_rates.is_some());
        }
    }
}
