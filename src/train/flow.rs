//! Optical-flow pre-training of a visual FlowNetS encoder.
//!
//! The authors start from FlowNetS trained for optical flow (FlyingChairs) and keep it frozen.
//! Trained from scratch on poses alone, our compact encoder learns the look of the scene rather
//! than its motion (the vision-only model predicted about the same speed for a frozen camera as
//! for a moving one). No flow dataset can be downloaded here, but the synthetic world renders a
//! depth image with every frame and knows every pose, so the true optical flow of each training
//! pair follows from geometry; the encoder learns it (a 3x3 convolution per tapped layer
//! regresses the flow averaged over that layer's cells) before it learns poses.

use super::pretext::{DenseSet, DenseTarget, FitConfig, TapHeads, train_val_sets};
use super::{Result, TrainError};
use crate::data::FramePair;
use crate::geometry::Pose;
use crate::model::flownet::{FlowNetEncoder, LAYER_NAMES};
use crate::sensors::{Calibration, DepthImage};
use candle_core::Tensor;
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

/// Depth used where a pixel saw nothing (sky) or has no valid depth, metres: far enough that
/// its flow is the rotation's alone.
pub const FAR_DEPTH_M: f64 = 1000.0;

/// Flow targets are in pixels divided by this (FlowNetS's `div_flow`).
pub const FLOW_SCALE_PX: f32 = 20.0;

/// Flow pre-training settings (recipe section `[flow_pretrain]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlowPretrain {
    /// Epochs over the training pairs.
    pub epochs: usize,
    /// Adam learning rate (constant).
    pub learning_rate: f64,
    /// Layers whose outputs predict the flow (FlowNetS names, e.g. `conv3_1`).
    #[serde(default = "default_layers")]
    pub layers: Vec<String>,
    /// The encoder to pre-train: `visual` (image pairs, the optical flow) or `lidar` (range
    /// image pairs, the flow of every return's cell; [`lidar_pair_flow`]).
    #[serde(default = "default_encoder")]
    pub encoder: crate::model::Modality,
}

fn default_encoder() -> crate::model::Modality {
    crate::model::Modality::Visual
}

fn default_layers() -> Vec<String> {
    ["conv3_1", "conv4_1", "conv5_1"].map(String::from).to_vec()
}

impl FlowPretrain {
    /// Indices of the tapped layers, ascending; an error names an unknown layer.
    pub fn taps(&self) -> Result<Vec<usize>> {
        super::pretext::tap_indices(&self.layers, &LAYER_NAMES, "flow_pretrain.layers")
    }
}

/// Dense optical flow `(2, h, w)` (x then y, pixels of an `h x w` image) from each pixel of
/// the later frame to where the same point was in the earlier frame: the later frame's depth
/// back-projected, moved by `cam_prev_from_cam_curr` and projected again. `fx`.. are the
/// intrinsics of the `h x w` image; `depth` may have another size (sampled at the nearest
/// pixel).
#[allow(clippy::too_many_arguments)]
pub fn optical_flow(
    depth: &DepthImage,
    cam_prev_from_cam_curr: &Pose,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    h: usize,
    w: usize,
) -> Vec<f32> {
    let (dw, dh) = (depth.width as usize, depth.height as usize);
    let mut out = vec![0f32; 2 * h * w];
    for y in 0..h {
        let sy = (((y as f64 + 0.5) * dh as f64 / h as f64) as usize).min(dh.saturating_sub(1));
        for x in 0..w {
            let sx = (((x as f64 + 0.5) * dw as f64 / w as f64) as usize).min(dw.saturating_sub(1));
            let z = depth.depth_m.get(sy * dw + sx).copied().unwrap_or(0.0) as f64;
            let z = if z.is_finite() && z > 0.0 {
                z.min(FAR_DEPTH_M)
            } else {
                FAR_DEPTH_M
            };
            let p = nalgebra::Point3::new((x as f64 - cx) / fx * z, (y as f64 - cy) / fy * z, z);
            let q = cam_prev_from_cam_curr * p;
            let (u, v) = if q.z > 1e-6 {
                (fx * q.x / q.z + cx, fy * q.y / q.z + cy)
            } else {
                // Behind the earlier camera: no valid flow; zero keeps the target bounded.
                (x as f64, y as f64)
            };
            out[y * w + x] = (u - x as f64) as f32;
            out[h * w + y * w + x] = (v - y as f64) as f32;
        }
    }
    out
}

/// `flow` `(2, h, w)` averaged over `s x s` cells: `(2, ceil(h / s), ceil(w / s))`, the size
/// of a FlowNetS layer of total stride `s` (the last cells may be partial).
pub fn pool_flow(flow: &[f32], h: usize, w: usize, s: usize) -> Vec<f32> {
    pool_cells(flow, 2, h, w, s)
}

/// `values` `(channels, h, w)` averaged over `s x s` cells: `(channels, ceil(h / s),
/// ceil(w / s))` (the last cells may be partial).
pub fn pool_cells(values: &[f32], channels: usize, h: usize, w: usize, s: usize) -> Vec<f32> {
    let flow = values;
    let (ph, pw) = (h.div_ceil(s), w.div_ceil(s));
    let mut out = vec![0f32; channels * ph * pw];
    for c in 0..channels {
        for cy in 0..ph {
            for cx in 0..pw {
                let (mut sum, mut n) = (0f32, 0f32);
                for y in cy * s..((cy + 1) * s).min(h) {
                    for x in cx * s..((cx + 1) * s).min(w) {
                        sum += flow[c * h * w + y * w + x];
                        n += 1.0;
                    }
                }
                out[c * ph * pw + cy * pw + cx] = sum / n.max(1.0);
            }
        }
    }
    out
}

/// The flow target of a pair at the model's input size, `(2, h, w)` in pixels; `None` without
/// depth, camera intrinsics or ground-truth poses.
pub fn pair_flow(pair: &FramePair, calib: &Calibration, h: usize, w: usize) -> Option<Vec<f32>> {
    let depth = pair.curr.depth.as_ref()?;
    let cam = calib.camera.as_ref()?;
    let (sx, sy) = (w as f64 / cam.width as f64, h as f64 / cam.height as f64);
    let world_from_cam_prev = pair.world_from_prev? * calib.body_from_camera;
    let world_from_cam_curr = pair.world_from_curr? * calib.body_from_camera;
    let prev_from_curr = world_from_cam_prev.inverse() * world_from_cam_curr;
    Some(optical_flow(
        depth,
        &prev_from_curr,
        cam.fx * sx,
        cam.fy * sy,
        (cam.cx + 0.5) * sx - 0.5,
        (cam.cy + 0.5) * sy - 0.5,
        h,
        w,
    ))
}

/// The range-image flow of a LIDAR pair, `(2, h, w)` (columns then rows, in cells of an `h x w`
/// range image of `proj`): for every cell of the later scan with a return (its nearest point),
/// where that point was in the earlier scan's image, the point moved by the motion between the
/// two scans; columns wrap around (the shorter way). Cells without a return are 0. `None`
/// without both scans' ground truth, the later scan or the LIDAR's mounting.
pub fn lidar_pair_flow(
    pair: &FramePair,
    calib: &Calibration,
    proj: &crate::sensors::RangeProjection,
    h: usize,
    w: usize,
) -> Option<Vec<f32>> {
    let scan = pair.curr.lidar.as_ref()?;
    let body_from_lidar = calib.body_from_lidar?;
    let prev_from_curr = (pair.world_from_prev? * body_from_lidar).inverse()
        * (pair.world_from_curr? * body_from_lidar);
    let (rows, cols) = (proj.rows as f64, proj.cols as f64);
    let (sy, sx) = (h as f64 / rows, w as f64 / cols);
    let mut out = vec![0f32; 2 * h * w];
    let mut nearest = vec![f32::INFINITY; h * w];
    for p in &scan.points_in_lidar {
        let p = p.map(|v| v as f64);
        let Some((row, col, r)) = proj.cell_of(p) else {
            continue;
        };
        let (y, x) = ((row * sy).round(), (col * sx).round());
        if y < 0.0 || y >= h as f64 {
            continue;
        }
        let cell = y as usize * w + (x as usize % w);
        let r = r as f32;
        if r >= nearest[cell] {
            continue;
        }
        let q = prev_from_curr * nalgebra::Point3::new(p[0], p[1], p[2]);
        let Some((row_prev, col_prev, _)) = proj.cell_of([q.x, q.y, q.z]) else {
            continue;
        };
        nearest[cell] = r;
        let dcol = (col_prev - col + cols / 2.0).rem_euclid(cols) - cols / 2.0;
        out[cell] = (dcol * sx) as f32;
        out[h * w + cell] = ((row_prev - row) * sy) as f32;
    }
    Some(out)
}

/// The flow heads: a 3x3 convolution to two channels on each tapped layer.
pub struct FlowHeads {
    taps: Vec<usize>,
    heads: TapHeads,
}

impl FlowHeads {
    /// Heads for `taps` of an encoder with per-layer `widths`, at `vb` (`flow_head.<layer>`).
    pub fn new(taps: &[usize], widths: &[usize], vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(Self {
            taps: taps.to_vec(),
            heads: TapHeads::new(taps, widths, &LAYER_NAMES, 3, 2, vb)?,
        })
    }

    /// The predicted flow at every tap, `(B, 2, h_i, w_i)` (scaled by [`FLOW_SCALE_PX`]).
    pub fn forward(&self, enc: &FlowNetEncoder, xs: &Tensor) -> candle_core::Result<Vec<Tensor>> {
        self.heads.forward(&enc.conv_taps(xs, &self.taps)?)
    }

    /// The tapped layers.
    pub fn taps(&self) -> &[usize] {
        &self.taps
    }
}

/// One epoch of flow pre-training in the training log.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FlowEpochLog {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Mean training loss (MSE of the flow / [`FLOW_SCALE_PX`], summed over the taps).
    pub train_loss: f64,
    /// The same on the validation pairs.
    pub val_loss: f64,
    /// Mean end-point error on the validation pairs at the finest tap, pixels.
    pub val_epe_px: f64,
    /// The same for a zero-flow prediction (the scale of the flow).
    pub zero_flow_epe_px: f64,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Summed per-tap MSE.
fn flow_loss(pred: &[Tensor], target: &[Tensor]) -> candle_core::Result<Tensor> {
    super::pretext::summed_over_taps(pred, target, |d| d.sqr()?.mean_all())
}

/// Per-cell end-point errors (pixels) of scaled `(B, 2, h, w)` flows, flattened.
fn end_point_errors(pred: &Tensor, target: &Tensor) -> candle_core::Result<Vec<f32>> {
    ((pred - target)?.sqr()?.sum(1)?.sqrt()? * FLOW_SCALE_PX as f64)?
        .flatten_all()?
        .to_vec1::<f32>()
}

/// Pre-trains the model's visual encoder for optical flow on the recipe's training sequences
/// (clean), validating on its validation sequences; returns the per-epoch log.
pub(super) fn pretrain(
    model: &crate::model::SelectFusion,
    varmap: &candle_nn::VarMap,
    recipe: &super::Recipe,
    fp: &FlowPretrain,
    stop: &std::sync::atomic::AtomicBool,
    report: super::Reporter<'_>,
) -> Result<Vec<FlowEpochLog>> {
    let device = recipe.device.open()?;
    let cfg = model.config();
    let (enc, fcfg) = match (model.flownet(fp.encoder), cfg.encoder(fp.encoder)) {
        (Some(enc), crate::model::EncoderConfig::FlowNet(fcfg)) => (enc, fcfg),
        _ => {
            return Err(TrainError::Recipe {
                name: recipe.name.clone(),
                message: format!(
                    "flow_pretrain needs a model with a {} (image-pair) encoder",
                    fp.encoder.name()
                ),
            });
        }
    };
    let taps = fp.taps()?;
    let (train, val) = flow_sets(recipe, cfg, fp, fcfg, &taps, &device, report)?;
    let head_map = candle_nn::VarMap::new();
    let heads = FlowHeads::new(
        &taps,
        &fcfg.widths,
        VarBuilder::from_varmap(&head_map, candle_core::DType::F32, &device).pp("flow_head"),
    )?;
    super::trainer::seeded_init(&head_map, recipe.seed, recipe.conv_init)?;
    let conv_prefix = fp.encoder.encoder_prefixes()[0];
    let mut vars = super::trainer::vars_where(varmap, |k| k.starts_with(conv_prefix))?;
    vars.extend(super::trainer::vars_where(&head_map, |_| true)?);
    let zero_flow_epe_px = zero_flow_epe_px(&val)?;
    let mut logs = Vec::new();
    super::pretext::fit(
        &FitConfig {
            name: &recipe.name,
            what: "flow",
            epochs: fp.epochs,
            learning_rate: fp.learning_rate,
            batch: recipe.batch * recipe.sequence_length,
            seed: recipe.seed,
        },
        vars,
        &train,
        &val,
        |x, _| heads.forward(enc, x),
        flow_loss,
        end_point_errors,
        |epoch, d| {
            let e = FlowEpochLog {
                epoch,
                train_loss: d.train_loss,
                val_loss: d.val_loss,
                val_epe_px: d.val_values.iter().map(|&v| v as f64).sum::<f64>()
                    / d.val_values.len().max(1) as f64,
                zero_flow_epe_px,
                seconds: d.seconds,
            };
            report.note(flow_epoch_line(&recipe.name, &e, LAYER_NAMES[taps[0]]));
            logs.push(e);
        },
        stop,
        report,
    )?;
    Ok(logs)
}

/// The line a finished flow epoch reports.
fn flow_epoch_line(name: &str, e: &FlowEpochLog, layer: &str) -> String {
    format!(
        "{name} flow epoch {}: train {:.5} val {:.5} (end-point error {:.2} px at {layer}, zero flow {:.2}) ({:.0} s)",
        e.epoch + 1,
        e.train_loss,
        e.val_loss,
        e.val_epe_px,
        e.zero_flow_epe_px,
        e.seconds
    )
}

/// The flow pre-training sets: the encoder's inputs and flow targets per tap (scaled) of every
/// clean pair with depth (or LIDAR scans) and ground truth, training and validation.
fn flow_sets(
    recipe: &super::Recipe,
    cfg: &crate::model::ModelConfig,
    fp: &FlowPretrain,
    fcfg: &crate::model::flownet::FlowNetConfig,
    taps: &[usize],
    device: &candle_core::Device,
    report: super::Reporter<'_>,
) -> Result<(DenseSet, DenseSet)> {
    use crate::model::Modality;
    // The encoder's inputs and flow targets per tap (scaled) of every clean pair with depth
    // (or LIDAR scans) and ground truth.
    let (h, w) = (fcfg.height, fcfg.width);
    let strides: Vec<usize> = taps.iter().map(|&t| FlowNetEncoder::stride_at(t)).collect();
    let lidar = fp.encoder == Modality::Lidar;
    let proj = cfg.lidar_layout;
    let spec = DenseTarget {
        m: fp.encoder,
        channels: 2,
        h,
        w,
        strides: &strides,
        divisor: FLOW_SCALE_PX,
        target: |pair: &FramePair, calib: &Calibration| {
            if lidar {
                lidar_pair_flow(pair, calib, &proj, h, w)
            } else {
                pair_flow(pair, calib, h, w)
            }
        },
        needs: "flow pre-training needs pairs with a depth image (a LIDAR scan for the lidar encoder), camera intrinsics and ground-truth poses (the synthetic worlds have them)",
    };
    train_val_sets(
        recipe,
        cfg,
        &spec,
        device,
        report,
        format!("{} flow data", recipe.name),
    )
}

/// The validation end-point error of predicting no flow at all, pixels (the baseline a
/// learnt flow must beat).
fn zero_flow_epe_px(val: &DenseSet) -> Result<f64> {
    let t = &val.targets[0];
    Ok((t.sqr()?.sum_keepdim(1)?.sqrt()? * FLOW_SCALE_PX as f64)?
        .mean_all()?
        .to_scalar::<f32>()? as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn plane(z: f32, w: u32, h: u32) -> DepthImage {
        DepthImage {
            width: w,
            height: h,
            depth_m: vec![z; (w * h) as usize],
        }
    }

    #[test]
    fn forward_motion_expands_and_rotation_ignores_depth() {
        let (w, h) = (32, 16);
        let (fx, cx, cy) = (20.0, 15.5, 7.5);
        // The camera moved 1 m forward: the earlier camera sees a point of the later frame at
        // depth z at z + 1, nearer the principal point by the factor z / (z + 1).
        let fwd = Pose::from_parts(Translation3::new(0.0, 0.0, 1.0), UnitQuaternion::identity());
        let f = optical_flow(&plane(4.0, w, h), &fwd, fx, fx, cx, cy, 16, 32);
        let (x, y) = (31usize, 15usize);
        let expect_u = (x as f64 - cx) * 4.0 / 5.0 + cx - x as f64;
        let expect_v = (y as f64 - cy) * 4.0 / 5.0 + cy - y as f64;
        assert!((f[y * 32 + x] as f64 - expect_u).abs() < 1e-4);
        assert!((f[16 * 32 + y * 32 + x] as f64 - expect_v).abs() < 1e-4);
        // The principal point does not move.
        let c = optical_flow(&plane(4.0, 2, 2), &fwd, fx, fx, 0.5, 0.5, 2, 2);
        assert!(c.iter().all(|v| v.abs() < 0.6));
        // A pure rotation about the camera's y axis shifts the centre by fx * tan(angle) at any
        // depth.
        let rot = Pose::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.05),
        );
        let near = optical_flow(&plane(2.0, w, h), &rot, fx, fx, cx, cy, 16, 32);
        let far = optical_flow(&plane(200.0, w, h), &rot, fx, fx, cx, cy, 16, 32);
        let i = 7 * 32 + 15;
        assert!((near[i] - far[i]).abs() < 1e-4);
        assert!(
            (near[i] as f64 - fx * 0.05f64.tan()).abs() < 0.05,
            "{}",
            near[i]
        );
    }

    /// The flow of a rendered pair, independent of the network: the earlier image sampled where
    /// the flow points reproduces the later image far better than the earlier image as it is.
    #[test]
    fn flow_of_a_rendered_pair_warps_the_earlier_image_onto_the_later() {
        use crate::data::{FramePairs, OpenOptions, PairingConfig, open_sequence};
        let seq = open_sequence(
            "synthetic:driving?seed=7&frames=40&width=192&height=64&lidar=0",
            &OpenOptions::default(),
        )
        .unwrap();
        let calib = seq.info().calibration.clone();
        let pair = FramePairs::new(seq.as_ref(), PairingConfig::default())
            .nth(30)
            .unwrap()
            .unwrap();
        let (h, w) = (64usize, 192usize);
        let flow = pair_flow(&pair, &calib, h, w).unwrap();
        let mean_abs: f32 = flow.iter().map(|v| v.abs()).sum::<f32>() / flow.len() as f32;
        assert!(mean_abs > 0.3, "the car moves: mean |flow| {mean_abs} px");
        let prev = pair.prev.image.as_ref().unwrap().to_rgb();
        let curr = pair.curr.image.as_ref().unwrap().to_rgb();
        let px = |img: &crate::sensors::Image, x: usize, y: usize| -> [f32; 3] {
            let i = 3 * (y * w + x);
            [0, 1, 2].map(|c| img.data[i + c] as f32)
        };
        let (mut warped, mut still, mut backwards, mut n) = (0f32, 0f32, 0f32, 0usize);
        // The lower half (road, near objects), where the motion is largest.
        for y in h / 2..h {
            for x in 0..w {
                let u = (x as f32 + flow[y * w + x]).round();
                let v = (y as f32 + flow[h * w + y * w + x]).round();
                if u < 0.0 || v < 0.0 || u >= w as f32 || v >= h as f32 {
                    continue;
                }
                // The flow followed the wrong way, clamped to the image.
                let ub = (x as f32 - flow[y * w + x])
                    .round()
                    .clamp(0.0, w as f32 - 1.0);
                let vb = (y as f32 - flow[h * w + y * w + x])
                    .round()
                    .clamp(0.0, h as f32 - 1.0);
                let c = px(&curr, x, y);
                let diff = |o: [f32; 3]| (0..3).map(|k| (c[k] - o[k]).abs()).sum::<f32>();
                warped += diff(px(&prev, u as usize, v as usize));
                still += diff(px(&prev, x, y));
                backwards += diff(px(&prev, ub as usize, vb as usize));
                n += 1;
            }
        }
        assert!(n > h * w / 4, "{n} pixels compared");
        // Measured: 13.7 against 31.5 (no motion) per pixel and channel sum.
        assert!(
            warped < 0.5 * still && warped < 0.5 * backwards,
            "warp error {:.2} vs no motion {:.2}, flow reversed {:.2}",
            warped / n as f32,
            still / n as f32,
            backwards / n as f32
        );
    }

    #[test]
    fn lidar_flow_follows_a_point_beside_the_road_backwards() {
        use crate::data::{Frame, FramePair};
        use crate::sensors::{LidarScan, RangeProjection};
        use std::sync::Arc;
        let proj = RangeProjection::HDL32;
        // A point 10 m to the left, level with the sensor; the body moved 1 m forward between
        // the scans, so in the earlier scan the point was 1 m further ahead.
        let scan = LidarScan {
            points_in_lidar: vec![[0.0, 10.0, 0.0]],
            intensity: None,
        };
        let frame = |t_ns, lidar| Frame {
            index: 0,
            t_ns,
            image: None,
            depth: None,
            lidar,
        };
        let pair = FramePair {
            index: 0,
            prev: Arc::new(frame(0, None)),
            curr: Arc::new(frame(100_000_000, Some(scan))),
            imu_window: Vec::new(),
            world_from_prev: Some(Pose::identity()),
            world_from_curr: Some(Pose::translation(1.0, 0.0, 0.0)),
        };
        let calib = Calibration {
            body_from_lidar: Some(Pose::translation(0.0, 0.0, 0.8)),
            ..Calibration::default()
        };
        let (h, w) = (proj.rows, proj.cols);
        let f = lidar_pair_flow(&pair, &calib, &proj, h, w).unwrap();
        let (row, col, _) = proj.cell_of([0.0, 10.0, 0.0]).unwrap();
        let cell = row.round() as usize * w + col.round() as usize;
        // Azimuth 90 deg then, atan2(10, 1) = 84.29 deg before: the column grows by 5.71 deg
        // over d_alpha (azimuth decreases to the right).
        let expect = (90.0f64 - 10f64.atan2(1.0).to_degrees()).to_radians() / proj.d_alpha_rad();
        assert!(
            (f[cell] as f64 - expect).abs() < 1e-3,
            "{} vs {expect}",
            f[cell]
        );
        assert!(
            f[h * w + cell].abs() < 1e-6,
            "a level point stays in its row"
        );
        // Every other cell has no return.
        let moved = f.iter().filter(|v| v.abs() > 0.0).count();
        assert_eq!(moved, 1);
    }

    #[test]
    fn pooled_flow_is_the_cell_mean() {
        let flow: Vec<f32> = (0..2 * 4 * 4).map(|v| v as f32).collect();
        let p = pool_flow(&flow, 4, 4, 2);
        assert_eq!(p, vec![2.5, 4.5, 10.5, 12.5, 18.5, 20.5, 26.5, 28.5]);
    }
}
