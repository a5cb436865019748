//! Optical-flow pre-training of a visual FlowNetS encoder.
//!
//! The authors start from FlowNetS trained for optical flow (FlyingChairs) and keep it frozen.
//! Trained from scratch on poses alone, our compact encoder learns the look of the scene rather
//! than its motion (the vision-only model predicted about the same speed for a frozen camera as
//! for a moving one). No flow dataset can be downloaded here, but the synthetic world renders a
//! depth image with every frame and knows every pose, so the true optical flow of each training
//! pair follows from geometry; the encoder learns it (a 3x3 convolution per tapped layer
//! regresses the flow averaged over that layer's cells) before it learns poses.

use super::{Result, TrainError};
use crate::data::FramePair;
use crate::geometry::Pose;
use crate::model::conv::{Conv2dLayer, ConvImpl, ConvSpec};
use crate::model::flownet::{FlowNetEncoder, LAYER_NAMES};
use crate::sensors::{Calibration, DepthImage};
use candle_core::{Module, Tensor};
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
}

fn default_layers() -> Vec<String> {
    ["conv3_1", "conv4_1", "conv5_1"].map(String::from).to_vec()
}

impl FlowPretrain {
    /// Indices of the tapped layers, ascending; an error names an unknown layer.
    pub fn taps(&self) -> Result<Vec<usize>> {
        let mut taps = self
            .layers
            .iter()
            .map(|l| {
                LAYER_NAMES
                    .iter()
                    .position(|n| n == l)
                    .ok_or_else(|| TrainError::File {
                        path: "flow_pretrain.layers".into(),
                        message: format!("unknown layer {l:?}; layers: {}", LAYER_NAMES.join(", ")),
                    })
            })
            .collect::<Result<Vec<_>>>()?;
        taps.sort_unstable();
        taps.dedup();
        if taps.is_empty() {
            return Err(TrainError::File {
                path: "flow_pretrain.layers".into(),
                message: "no layers".into(),
            });
        }
        Ok(taps)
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

/// The flow heads: a 3x3 convolution to two channels on each tapped layer.
pub struct FlowHeads {
    taps: Vec<usize>,
    heads: Vec<Conv2dLayer>,
}

impl FlowHeads {
    /// Heads for `taps` of an encoder with per-layer `widths`, at `vb` (`flow_head.<layer>`).
    pub fn new(taps: &[usize], widths: &[usize], vb: VarBuilder) -> candle_core::Result<Self> {
        let heads = taps
            .iter()
            .map(|&i| {
                let spec = ConvSpec {
                    c_in: widths[i],
                    c_out: 2,
                    k: 3,
                    stride: 1,
                    padding: 1,
                    bias: true,
                };
                Conv2dLayer::new(spec, ConvImpl::default(), vb.pp(LAYER_NAMES[i]))
            })
            .collect::<candle_core::Result<Vec<_>>>()?;
        Ok(Self {
            taps: taps.to_vec(),
            heads,
        })
    }

    /// The predicted flow at every tap, `(B, 2, h_i, w_i)` (scaled by [`FLOW_SCALE_PX`]).
    pub fn forward(&self, enc: &FlowNetEncoder, xs: &Tensor) -> candle_core::Result<Vec<Tensor>> {
        let feats = enc.conv_taps(xs, &self.taps)?;
        feats
            .iter()
            .zip(&self.heads)
            .map(|(f, h)| h.forward(f))
            .collect()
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

/// Visual inputs `(N, 6, H, W)` and flow targets per tap `(N, 2, h_i, w_i)` (scaled) of every
/// clean pair of `sequences` that has depth and ground truth.
struct FlowSet {
    inputs: Tensor,
    targets: Vec<Tensor>,
}

fn flow_set(
    sequences: &[String],
    cfg: &crate::model::ModelConfig,
    taps: &[usize],
    device: &candle_core::Device,
    mut progress: impl FnMut(usize),
) -> Result<FlowSet> {
    use crate::data::{OpenOptions, open_sequence};
    let (h, w) = (cfg.flownet.height, cfg.flownet.width);
    let pairing = super::dataset::model_pairing(cfg);
    let proj = crate::sensors::RangeProjection::HDL32;
    let mut inputs = Vec::new();
    let mut targets: Vec<Vec<Tensor>> = vec![Vec::new(); taps.len()];
    for spec in sequences {
        let seq = open_sequence(spec, &OpenOptions::default())?;
        let calib = seq.info().calibration.clone();
        for pair in crate::data::FramePairs::new(seq.as_ref(), pairing) {
            let pair = pair?;
            let Some(flow) = pair_flow(&pair, &calib, h, w) else {
                continue;
            };
            inputs.push(crate::model::input::modality_input(
                &pair,
                cfg,
                crate::model::Modality::Visual,
                &proj,
                device,
            )?);
            for (k, &tap) in taps.iter().enumerate() {
                let s = FlowNetEncoder::stride_at(tap);
                let pooled: Vec<f32> = pool_flow(&flow, h, w, s)
                    .into_iter()
                    .map(|v| v / FLOW_SCALE_PX)
                    .collect();
                targets[k].push(Tensor::from_vec(
                    pooled,
                    (1, 2, h.div_ceil(s), w.div_ceil(s)),
                    device,
                )?);
            }
            progress(inputs.len());
        }
    }
    if inputs.is_empty() {
        return Err(TrainError::File {
            path: sequences.join(",").into(),
            message: "flow pre-training needs pairs with a depth image, camera intrinsics and ground-truth poses (the synthetic worlds have them)".into(),
        });
    }
    Ok(FlowSet {
        inputs: Tensor::cat(&inputs, 0)?,
        targets: targets
            .iter()
            .map(|t| Tensor::cat(t, 0))
            .collect::<candle_core::Result<Vec<_>>>()?,
    })
}

/// Summed per-tap MSE and the finest tap's mean end-point error (pixels).
fn flow_loss(pred: &[Tensor], target: &[Tensor]) -> candle_core::Result<(Tensor, Tensor)> {
    let mut loss: Option<Tensor> = None;
    for (p, t) in pred.iter().zip(target) {
        let l = (p - t)?.sqr()?.mean_all()?;
        loss = Some(match loss {
            Some(a) => (a + l)?,
            None => l,
        });
    }
    let epe = ((&pred[0] - &target[0])?.sqr()?.sum_keepdim(1)?.sqrt()? * FLOW_SCALE_PX as f64)?
        .mean_all()?;
    Ok((loss.expect("at least one tap"), epe))
}

/// Pre-trains the model's visual encoder for optical flow on the recipe's training sequences
/// (clean), validating on its validation sequences; returns the per-epoch log.
pub(super) fn pretrain(
    model: &crate::model::SelectFusion,
    varmap: &candle_nn::VarMap,
    recipe: &super::Recipe,
    fp: &FlowPretrain,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<Vec<FlowEpochLog>> {
    use candle_nn::Optimizer;
    use rand::seq::SliceRandom;
    let device = candle_core::Device::Cpu;
    let cfg = model.config();
    let enc = model
        .flownet(crate::model::Modality::Visual)
        .ok_or_else(|| TrainError::File {
            path: recipe.name.clone().into(),
            message: "flow_pretrain needs a model with a visual (image-pair) encoder".into(),
        })?;
    let taps = fp.taps()?;
    let pb = super::trainer::bar(0, format!("{} flow data", recipe.name));
    let train = flow_set(&recipe.data.train, cfg, &taps, &device, |n| {
        pb.set_position(n as u64)
    })?;
    let val = flow_set(&recipe.data.validation, cfg, &taps, &device, |n| {
        pb.set_position(n as u64)
    })?;
    pb.finish_and_clear();
    let head_map = candle_nn::VarMap::new();
    let heads = FlowHeads::new(
        &taps,
        &cfg.flownet.widths,
        VarBuilder::from_varmap(&head_map, candle_core::DType::F32, &device).pp("flow_head"),
    )?;
    super::trainer::seeded_init(&head_map, recipe.seed, recipe.conv_init)?;
    let mut vars = super::trainer::vars_where(varmap, |k| k.starts_with("flownet."))?;
    vars.extend(super::trainer::vars_where(&head_map, |_| true)?);
    let mut opt = candle_nn::AdamW::new(
        vars,
        candle_nn::ParamsAdamW {
            lr: fp.learning_rate,
            weight_decay: 0.0,
            ..Default::default()
        },
    )?;
    let n = train.inputs.dim(0)?;
    let batch = (recipe.batch * recipe.sequence_length).max(1);
    let zero_flow_epe_px = {
        let t = &val.targets[0];
        (t.sqr()?.sum_keepdim(1)?.sqrt()? * FLOW_SCALE_PX as f64)?
            .mean_all()?
            .to_scalar::<f32>()? as f64
    };
    let mut logs = Vec::new();
    for epoch in 0..fp.epochs {
        let start = std::time::Instant::now();
        let mut order: Vec<u32> = (0..n as u32).collect();
        order.shuffle(&mut crate::rng::rng_for(
            recipe.seed,
            "flow-order",
            epoch as u64,
        ));
        let pb = super::trainer::bar(
            n.div_ceil(batch) as u64,
            format!("{} flow epoch {}/{}", recipe.name, epoch + 1, fp.epochs),
        );
        let (mut sum, mut count) = (0.0, 0usize);
        for (i, ids) in order.chunks(batch).enumerate() {
            let idx = Tensor::new(ids, &device)?;
            let x = train.inputs.index_select(&idx, 0)?;
            let t: Vec<Tensor> = train
                .targets
                .iter()
                .map(|t| t.index_select(&idx, 0))
                .collect::<candle_core::Result<_>>()?;
            let pred = heads.forward(enc, &x)?;
            let (loss, _) = flow_loss(&pred, &t)?;
            opt.backward_step(&loss)?;
            sum += loss.to_scalar::<f32>()? as f64;
            count += 1;
            pb.set_position(i as u64 + 1);
            pb.set_message(format!("flow loss {:.5}", sum / count as f64));
            if stop.load(std::sync::atomic::Ordering::SeqCst) {
                break;
            }
        }
        pb.finish_and_clear();
        let (mut vl, mut ve, mut vn) = (0.0, 0.0, 0usize);
        let nv = val.inputs.dim(0)?;
        for s in (0..nv).step_by(batch) {
            let len = batch.min(nv - s);
            let x = val.inputs.narrow(0, s, len)?;
            let t: Vec<Tensor> = val
                .targets
                .iter()
                .map(|t| t.narrow(0, s, len))
                .collect::<candle_core::Result<_>>()?;
            let pred = heads.forward(enc, &x)?;
            let (loss, epe) = flow_loss(&pred, &t)?;
            vl += loss.to_scalar::<f32>()? as f64 * len as f64;
            ve += epe.to_scalar::<f32>()? as f64 * len as f64;
            vn += len;
        }
        let e = FlowEpochLog {
            epoch,
            train_loss: sum / count.max(1) as f64,
            val_loss: vl / vn.max(1) as f64,
            val_epe_px: ve / vn.max(1) as f64,
            zero_flow_epe_px,
            seconds: start.elapsed().as_secs_f64(),
        };
        eprintln!(
            "{} flow epoch {}: train {:.5} val {:.5} (end-point error {:.2} px at {}, zero flow {:.2}) ({:.0} s)",
            recipe.name,
            epoch + 1,
            e.train_loss,
            e.val_loss,
            e.val_epe_px,
            LAYER_NAMES[taps[0]],
            e.zero_flow_epe_px,
            e.seconds
        );
        logs.push(e);
        if stop.load(std::sync::atomic::Ordering::SeqCst) {
            break;
        }
    }
    Ok(logs)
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
    fn pooled_flow_is_the_cell_mean() {
        let flow: Vec<f32> = (0..2 * 4 * 4).map(|v| v as f32).collect();
        let p = pool_flow(&flow, 4, 4, 2);
        assert_eq!(p, vec![2.5, 4.5, 10.5, 12.5, 18.5, 20.5, 26.5, 28.5]);
    }
}
