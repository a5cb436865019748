//! Scene-coordinate pre-training of the relocalization ResNet encoders.
//!
//! The paper starts its RGB and depth ResNet18 encoders from ImageNet weights, which cannot be
//! downloaded here; trained from scratch on poses alone, our compact encoders did not even fit
//! their training takes (the regressed pose stayed near the room's middle). The synthetic room
//! renders a depth image with every frame and knows every pose, so every pixel's scene
//! coordinate (where in the room it sees, metres in the world frame) follows from geometry: the
//! encoder learns to regress it, averaged over the cells of tapped stages (a 1x1 convolution
//! per stage), before it learns poses. This is the dense target of scene-coordinate regression
//! relocalizers, used here only as a pretext for the paper's pose regression.

use super::pretext::{DenseSet, DenseTarget, FitConfig, TapHeads, train_val_sets};
use super::{Result, TrainError};
use crate::data::FramePair;
use crate::geometry::Pose;
use crate::model::resnet::{ResNetConfig, ResNetEncoder};
use crate::model::{Modality, SelectFusion};
use crate::sensors::{Calibration, DepthImage};
use candle_core::Tensor;
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

/// Stage names of the ResNet encoders (torchvision's).
pub const STAGE_NAMES: [&str; 4] = ["layer1", "layer2", "layer3", "layer4"];

/// Scene-coordinate pre-training settings (recipe section `[scene_coord_pretrain]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneCoordPretrain {
    /// Epochs over the training frames.
    pub epochs: usize,
    /// Adam learning rate (constant).
    pub learning_rate: f64,
    /// Stages whose outputs regress the scene coordinates (`layer1`..`layer4`).
    #[serde(default = "default_stages")]
    pub stages: Vec<String>,
}

fn default_stages() -> Vec<String> {
    ["layer3", "layer4"].map(String::from).to_vec()
}

impl SceneCoordPretrain {
    /// Indices of the tapped stages, ascending; an error names an unknown stage.
    pub fn taps(&self) -> Result<Vec<usize>> {
        super::pretext::tap_indices(&self.stages, &STAGE_NAMES, "scene_coord_pretrain.stages")
    }
}

/// Scene coordinates `(3, h, w)` (world x, y, z in metres, channel-major) of every pixel of an
/// `h x w` image: its depth back-projected through the intrinsics `fx`.. (of the `h x w`
/// image) and moved by `world_from_camera`; `depth` may have another size (sampled at the
/// nearest pixel). `None` where a sampled pixel has no valid depth.
#[allow(clippy::too_many_arguments)]
pub fn scene_coordinates(
    depth: &DepthImage,
    world_from_camera: &Pose,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    h: usize,
    w: usize,
) -> Option<Vec<f32>> {
    let (dw, dh) = (depth.width as usize, depth.height as usize);
    let mut out = vec![0f32; 3 * h * w];
    for y in 0..h {
        let sy = (((y as f64 + 0.5) * dh as f64 / h as f64) as usize).min(dh.saturating_sub(1));
        for x in 0..w {
            let sx = (((x as f64 + 0.5) * dw as f64 / w as f64) as usize).min(dw.saturating_sub(1));
            let z = *depth.depth_m.get(sy * dw + sx)? as f64;
            if !(z.is_finite() && z > 0.0) {
                return None;
            }
            let p = nalgebra::Point3::new((x as f64 - cx) / fx * z, (y as f64 - cy) / fy * z, z);
            let q = world_from_camera * p;
            for (c, v) in [q.x, q.y, q.z].into_iter().enumerate() {
                out[c * h * w + y * w + x] = v as f32;
            }
        }
    }
    Some(out)
}

/// The scene-coordinate target of a pair's later frame at the model's input size, `(3, h, w)`;
/// `None` without depth, camera intrinsics or ground truth, or with a pixel of no depth.
pub fn frame_scene_coordinates(
    pair: &FramePair,
    calib: &Calibration,
    h: usize,
    w: usize,
) -> Option<Vec<f32>> {
    let depth = pair.curr.depth.as_ref()?;
    let cam = calib.camera.as_ref()?;
    let (sx, sy) = (w as f64 / cam.width as f64, h as f64 / cam.height as f64);
    let world_from_camera = pair.world_from_curr? * calib.body_from_camera;
    scene_coordinates(
        depth,
        &world_from_camera,
        cam.fx * sx,
        cam.fy * sy,
        (cam.cx + 0.5) * sx - 0.5,
        (cam.cy + 0.5) * sy - 0.5,
        h,
        w,
    )
}

/// One epoch of scene-coordinate pre-training in the training log.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SceneCoordEpochLog {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Mean training loss (mean absolute error in metres, summed over the taps).
    pub train_loss: f64,
    /// The same on the validation frames.
    pub val_loss: f64,
    /// Median distance of the predicted from the true cell coordinate on the validation
    /// frames at the finest tap, metres.
    pub val_error_m: f64,
    /// The same for predicting the training frames' mean coordinate everywhere (the scale of
    /// the task).
    pub mean_error_m: f64,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Summed per-tap mean absolute error (metres).
fn scene_loss(pred: &[Tensor], target: &[Tensor]) -> candle_core::Result<Tensor> {
    super::pretext::summed_over_taps(pred, target, |d| d.abs()?.mean_all())
}

/// Per-cell distances `|p - t|` (metres) of `(B, 3, h, w)` tensors, flattened.
fn cell_distances(pred: &Tensor, target: &Tensor) -> candle_core::Result<Vec<f32>> {
    (pred.broadcast_sub(target))?
        .sqr()?
        .sum(1)?
        .sqrt()?
        .flatten_all()?
        .to_vec1::<f32>()
}

fn median(v: &mut [f32]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f32::total_cmp);
    v[v.len() / 2] as f64
}

/// Pre-trains the model's ResNet encoder (RGB or depth) for scene coordinates on the recipe's
/// training sequences (clean), validating on its validation sequences; returns the per-epoch
/// log.
pub(super) fn pretrain(
    model: &SelectFusion,
    varmap: &candle_nn::VarMap,
    recipe: &super::Recipe,
    sp: &SceneCoordPretrain,
    stop: &std::sync::atomic::AtomicBool,
    report: super::Reporter<'_>,
) -> Result<Vec<SceneCoordEpochLog>> {
    let device = recipe.device.open()?;
    let cfg = model.config();
    let (m, enc, rcfg) = resnet_encoder(model, recipe)?;
    let widths = rcfg.stage_widths;
    let taps = sp.taps()?;
    let (train, val) = scene_sets(recipe, cfg, m, rcfg, &taps, &device, report)?;
    let head_map = candle_nn::VarMap::new();
    let heads = TapHeads::new(
        &taps,
        &widths,
        &STAGE_NAMES,
        1,
        3,
        VarBuilder::from_varmap(&head_map, candle_core::DType::F32, &device).pp("scene_head"),
    )?;
    super::trainer::seeded_init(&head_map, recipe.seed, recipe.conv_init)?;
    // The encoder's stages (its projection `fc` is not reached) and the heads.
    let prefix = m.encoder_prefixes()[0];
    let fc = format!("{prefix}fc.");
    let mut vars =
        super::trainer::vars_where(varmap, |k| k.starts_with(prefix) && !k.starts_with(&fc))?;
    vars.extend(super::trainer::vars_where(&head_map, |_| true)?);
    let mean_error_m = mean_coordinate_error_m(&train, &val)?;
    let mut logs = Vec::new();
    super::pretext::fit(
        &FitConfig {
            name: &recipe.name,
            what: "scene",
            epochs: sp.epochs,
            learning_rate: sp.learning_rate,
            batch: recipe.batch * recipe.sequence_length,
            seed: recipe.seed,
        },
        vars,
        &train,
        &val,
        |x, train| heads.forward(&enc.stage_taps_t(x, &taps, train)?),
        scene_loss,
        cell_distances,
        |epoch, d| {
            let mut values = d.val_values.clone();
            let e = SceneCoordEpochLog {
                epoch,
                train_loss: d.train_loss,
                val_loss: d.val_loss,
                val_error_m: median(&mut values),
                mean_error_m,
                seconds: d.seconds,
            };
            report.note(scene_epoch_line(&recipe.name, &e, STAGE_NAMES[taps[0]]));
            logs.push(e);
        },
        stop,
        report,
    )?;
    Ok(logs)
}

/// The line a finished scene-coordinate epoch reports.
fn scene_epoch_line(name: &str, e: &SceneCoordEpochLog, stage: &str) -> String {
    format!(
        "{name} scene epoch {}: train {:.4} val {:.4} (median cell error {:.3} m at {stage}, mean coordinate {:.3} m) ({:.0} s)",
        e.epoch + 1,
        e.train_loss,
        e.val_loss,
        e.val_error_m,
        e.mean_error_m,
        e.seconds
    )
}

/// The model's ResNet encoder (RGB first, else depth) that the pre-training teaches, with
/// its modality and config.
fn resnet_encoder<'m>(
    model: &'m SelectFusion,
    recipe: &super::Recipe,
) -> Result<(Modality, &'m ResNetEncoder, &'m ResNetConfig)> {
    [Modality::Rgb, Modality::Depth]
        .into_iter()
        .find_map(|m| match (model.resnet(m), model.config().encoder(m)) {
            (Some(e), crate::model::EncoderConfig::ResNet(c)) => Some((m, e, c)),
            _ => None,
        })
        .ok_or_else(|| TrainError::Recipe {
            name: recipe.name.clone(),
            message: "scene_coord_pretrain needs a model with an RGB or depth (ResNet) encoder"
                .into(),
        })
}

/// The scene-coordinate sets: modality `m`'s inputs and scene-coordinate targets per tap of
/// every clean frame pair with a complete depth image and ground truth, training and
/// validation.
fn scene_sets(
    recipe: &super::Recipe,
    cfg: &crate::model::ModelConfig,
    m: Modality,
    rcfg: &ResNetConfig,
    taps: &[usize],
    device: &candle_core::Device,
    report: super::Reporter<'_>,
) -> Result<(DenseSet, DenseSet)> {
    let (h, w) = (rcfg.height, rcfg.width);
    let strides: Vec<usize> = taps.iter().map(|&t| ResNetEncoder::stride_at(t)).collect();
    let spec = DenseTarget {
        m,
        channels: 3,
        h,
        w,
        strides: &strides,
        divisor: 1.0,
        target: |pair: &FramePair, calib: &Calibration| frame_scene_coordinates(pair, calib, h, w),
        needs: "scene-coordinate pre-training needs frames with a complete depth image, camera intrinsics and ground-truth poses (the synthetic room has them)",
    };
    train_val_sets(
        recipe,
        cfg,
        &spec,
        device,
        report,
        format!("{} scene-coordinate data", recipe.name),
    )
}

/// The baseline: the median validation error of putting every cell at the training frames'
/// mean coordinate, metres.
fn mean_coordinate_error_m(train: &DenseSet, val: &DenseSet) -> Result<f64> {
    let mean = train.targets[0]
        .mean_keepdim(0)?
        .mean_keepdim(2)?
        .mean_keepdim(3)?;
    Ok(median(&mut cell_distances(&mean, &val.targets[0])?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn scene_coordinates_back_project_the_depth_into_the_world() {
        let (w, h) = (4usize, 2usize);
        let depth = DepthImage {
            width: w as u32,
            height: h as u32,
            depth_m: vec![2.0; w * h],
        };
        // A camera 1 m up the world z axis, turned a quarter turn about it.
        let world_from_camera = Pose::from_parts(
            Translation3::new(0.0, 0.0, 1.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        );
        let (fx, cx, cy) = (2.0, 1.5, 0.5);
        let c = scene_coordinates(&depth, &world_from_camera, fx, fx, cx, cy, h, w).unwrap();
        // Pixel (3, 1): camera point ((3 - 1.5) / 2 * 2, (1 - 0.5) / 2 * 2, 2) = (1.5, 0.5, 2);
        // turned about z: (-0.5, 1.5, 2), then up 1 m.
        let i = w + 3;
        let got = [c[i], c[h * w + i], c[2 * h * w + i]];
        for (g, e) in got.iter().zip([-0.5f32, 1.5, 3.0]) {
            assert!((g - e).abs() < 1e-5, "{got:?}");
        }
        // No depth, no target.
        let mut holed = depth.clone();
        holed.depth_m[0] = 0.0;
        assert!(scene_coordinates(&holed, &world_from_camera, fx, fx, cx, cy, h, w).is_none());
    }

    /// On a rendered room frame the scene coordinates lie inside the room and at the rendered
    /// depth from the camera.
    #[test]
    fn rendered_room_frame_sees_points_inside_the_room() {
        use crate::data::{FramePairs, OpenOptions, PairingConfig, open_sequence};
        let seq = open_sequence(
            "synthetic:room?seed=1&take=3&frames=5&width=64&height=64",
            &OpenOptions::default(),
        )
        .unwrap();
        let calib = seq.info().calibration.clone();
        let pair = FramePairs::new(seq.as_ref(), PairingConfig::default())
            .next()
            .unwrap()
            .unwrap();
        let c = frame_scene_coordinates(&pair, &calib, 64, 64).unwrap();
        let n = 64 * 64;
        let cam = (pair.world_from_curr.unwrap() * calib.body_from_camera)
            .translation
            .vector;
        let depth = pair.curr.depth.as_ref().unwrap();
        for i in (0..n).step_by(97) {
            let p = [c[i], c[n + i], c[2 * n + i]];
            // The room is at most 7 x 6 x 3 m with its corner at the origin (walls 0.1 m thick).
            assert!(
                p[0] > -0.2 && p[0] < 7.2 && p[1] > -0.2 && p[1] < 6.2 && p[2] > -0.2 && p[2] < 3.2,
                "pixel {i}: {p:?}"
            );
            let range = ((p[0] as f64 - cam.x).powi(2)
                + (p[1] as f64 - cam.y).powi(2)
                + (p[2] as f64 - cam.z).powi(2))
            .sqrt();
            assert!(
                range + 1e-3 >= depth.depth_m[i] as f64,
                "range is at least the z depth"
            );
        }
    }
}
