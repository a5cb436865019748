//! What the dense pre-training tasks share ([`super::flow`], [`super::scene_coords`]): tapped
//! layers named in the recipe, one small convolution head per tap, and the Adam loop over a
//! set of inputs with a dense target per tap, validated every epoch.

use super::{Result, TrainError};
use crate::model::conv::{Conv2dLayer, ConvImpl, ConvSpec};
use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;

/// Indices (ascending, deduplicated) of the layers `names` among `all`; `field` names the
/// recipe field in errors (an unknown layer, or none).
pub(super) fn tap_indices(names: &[String], all: &[&str], field: &str) -> Result<Vec<usize>> {
    let mut taps = names
        .iter()
        .map(|l| {
            all.iter()
                .position(|n| n == l)
                .ok_or_else(|| TrainError::RecipeOption {
                    option: field.into(),
                    message: format!("unknown layer {l:?}; layers: {}", all.join(", ")),
                })
        })
        .collect::<Result<Vec<_>>>()?;
    taps.sort_unstable();
    taps.dedup();
    if taps.is_empty() {
        return Err(TrainError::RecipeOption {
            option: field.into(),
            message: "no layers".into(),
        });
    }
    Ok(taps)
}

/// A `k x k` convolution to `c_out` channels on each tapped layer, at `vb.<layer name>`.
pub struct TapHeads {
    heads: Vec<Conv2dLayer>,
}

impl TapHeads {
    /// Heads for `taps` of an encoder with per-layer `widths` and layer `names`.
    pub fn new(
        taps: &[usize],
        widths: &[usize],
        names: &[&str],
        k: usize,
        c_out: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        let heads = taps
            .iter()
            .map(|&i| {
                let spec = ConvSpec {
                    c_in: widths[i],
                    c_out,
                    k,
                    stride: 1,
                    padding: (k - 1) / 2,
                    bias: true,
                };
                Conv2dLayer::new(spec, ConvImpl::default(), vb.pp(names[i]))
            })
            .collect::<candle_core::Result<Vec<_>>>()?;
        Ok(Self { heads })
    }

    /// Each head on its tapped layer's output.
    pub fn forward(&self, feats: &[Tensor]) -> candle_core::Result<Vec<Tensor>> {
        feats
            .iter()
            .zip(&self.heads)
            .map(|(f, h)| h.forward(f))
            .collect()
    }
}

/// Inputs `(N, ..)` and a target `(N, c, h_i, w_i)` per tap.
pub(super) struct DenseSet {
    pub inputs: Tensor,
    pub targets: Vec<Tensor>,
}

impl DenseSet {
    /// Stacks per-sample inputs and per-tap targets; an error names `sequences` when there is
    /// no sample (`needs` says what a sample needs).
    pub fn stack(
        inputs: Vec<Tensor>,
        targets: Vec<Vec<Tensor>>,
        sequences: &[String],
        needs: &str,
    ) -> Result<Self> {
        if inputs.is_empty() {
            return Err(TrainError::NoData {
                sequences: sequences.join(","),
                message: needs.into(),
            });
        }
        Ok(Self {
            inputs: Tensor::cat(&inputs, 0)?,
            targets: targets
                .iter()
                .map(|t| Tensor::cat(t, 0))
                .collect::<candle_core::Result<Vec<_>>>()?,
        })
    }
}

/// What [`dense_set`] builds: modality `m`'s input of every clean pair of the sequences for
/// which `target(pair, calibration)` gives a dense `(channels, h, w)` target, with that target
/// averaged over the cells of each tap's total stride (`strides`) and divided by `divisor`.
pub(super) struct DenseTarget<'a, F> {
    pub m: crate::model::Modality,
    pub channels: usize,
    pub h: usize,
    pub w: usize,
    pub strides: &'a [usize],
    pub divisor: f32,
    pub target: F,
    /// The error when no pair has a target: what a pair needs.
    pub needs: &'a str,
}

/// Builds the [`DenseSet`] that `spec` describes from `sequences`, reporting the number of
/// samples so far to `progress`.
fn dense_set<F>(
    sequences: &[String],
    open: &crate::data::OpenOptions,
    cfg: &crate::model::ModelConfig,
    spec: &DenseTarget<F>,
    device: &candle_core::Device,
    mut progress: impl FnMut(usize),
) -> Result<DenseSet>
where
    F: Fn(&crate::data::FramePair, &crate::sensors::Calibration) -> Option<Vec<f32>>,
{
    use crate::data::open_sequence;
    let (h, w) = (spec.h, spec.w);
    let pairing = super::dataset::model_pairing(cfg);
    let mut inputs = Vec::new();
    let mut targets: Vec<Vec<Tensor>> = vec![Vec::new(); spec.strides.len()];
    for name in sequences {
        let seq = open_sequence(name, open)?;
        super::dataset::check_lidar_layout(name, seq.as_ref(), cfg)?;
        let calib = seq.info().calibration.clone();
        for pair in crate::data::FramePairs::new(seq.as_ref(), pairing) {
            let pair = pair?;
            let Some(dense) = (spec.target)(&pair, &calib) else {
                continue;
            };
            inputs.push(crate::model::input::modality_input(
                &pair, cfg, spec.m, device,
            )?);
            for (k, &s) in spec.strides.iter().enumerate() {
                let pooled: Vec<f32> = super::flow::pool_cells(&dense, spec.channels, h, w, s)
                    .into_iter()
                    .map(|v| v / spec.divisor)
                    .collect();
                targets[k].push(Tensor::from_vec(
                    pooled,
                    (1, spec.channels, h.div_ceil(s), w.div_ceil(s)),
                    device,
                )?);
            }
            progress(inputs.len());
        }
    }
    DenseSet::stack(inputs, targets, sequences, spec.needs)
}

/// The recipe's training and validation [`DenseSet`]s of `spec`, built as one reported stage
/// named `label`.
pub(super) fn train_val_sets<F>(
    recipe: &super::Recipe,
    cfg: &crate::model::ModelConfig,
    spec: &DenseTarget<F>,
    device: &candle_core::Device,
    report: super::Reporter<'_>,
    label: String,
) -> Result<(DenseSet, DenseSet)>
where
    F: Fn(&crate::data::FramePair, &crate::sensors::Calibration) -> Option<Vec<f32>>,
{
    report.begin(label, 0);
    let step = |n: usize| report.step(n as u64, String::new());
    let open = &recipe.data.open;
    let train = dense_set(&recipe.data.train, open, cfg, spec, device, step)?;
    let val = dense_set(&recipe.data.validation, open, cfg, spec, device, step)?;
    report.end();
    Ok((train, val))
}

/// `per_tap(pred_i - target_i)` summed over the taps, in tap order.
pub(super) fn summed_over_taps(
    pred: &[Tensor],
    target: &[Tensor],
    per_tap: impl Fn(Tensor) -> candle_core::Result<Tensor>,
) -> candle_core::Result<Tensor> {
    let mut loss: Option<Tensor> = None;
    for (p, t) in pred.iter().zip(target) {
        let l = per_tap((p - t)?)?;
        loss = Some(match loss {
            Some(a) => (a + l)?,
            None => l,
        });
    }
    loss.ok_or_else(|| candle_core::Error::Msg("no taps".into()))
}

/// One epoch of [`fit`]: mean training loss, mean validation loss and the validation metric's
/// per-element values at the first tap (for the caller to reduce), and the wall time.
pub(super) struct DenseEpoch {
    pub train_loss: f64,
    pub val_loss: f64,
    pub val_values: Vec<f32>,
    pub seconds: f64,
}

/// How [`fit`] runs.
pub(super) struct FitConfig<'a> {
    /// Progress-bar and log name (the recipe's).
    pub name: &'a str,
    /// What the epochs are called in the progress bar (`flow`, `scene`).
    pub what: &'a str,
    /// Epochs, Adam learning rate (constant), batch size and shuffle seed.
    pub epochs: usize,
    pub learning_rate: f64,
    pub batch: usize,
    pub seed: u64,
}

/// Trains `vars` with Adam (no weight decay) on `train` for `cfg.epochs` epochs, in an order
/// shuffled by `cfg.seed` per epoch, validating on `val` after each; `forward(x, train)` gives
/// the per-tap predictions, `loss(pred, target)` the scalar loss, `metric(pred, target)` the
/// per-element validation values at the first tap; `on_epoch` sees every epoch as it ends.
/// Stops after the current step when `stop` is set.
#[allow(clippy::too_many_arguments)]
pub(super) fn fit(
    cfg: &FitConfig,
    vars: Vec<candle_core::Var>,
    train: &DenseSet,
    val: &DenseSet,
    forward: impl Fn(&Tensor, bool) -> candle_core::Result<Vec<Tensor>>,
    loss: impl Fn(&[Tensor], &[Tensor]) -> candle_core::Result<Tensor>,
    metric: impl Fn(&Tensor, &Tensor) -> candle_core::Result<Vec<f32>>,
    mut on_epoch: impl FnMut(usize, &DenseEpoch),
    stop: &std::sync::atomic::AtomicBool,
    report: super::Reporter<'_>,
) -> Result<()> {
    let device = train.inputs.device().clone();
    let mut opt = super::Adam::new(
        vars,
        candle_nn::ParamsAdamW {
            lr: cfg.learning_rate,
            weight_decay: 0.0,
            ..Default::default()
        },
    )?;
    let n = train.inputs.dim(0)?;
    let batch = cfg.batch.max(1);
    let rows = |set: &DenseSet, idx: &Tensor| -> candle_core::Result<(Tensor, Vec<Tensor>)> {
        let t = set
            .targets
            .iter()
            .map(|t| t.index_select(idx, 0))
            .collect::<candle_core::Result<_>>()?;
        Ok((set.inputs.index_select(idx, 0)?, t))
    };
    for epoch in 0..cfg.epochs {
        let start = std::time::Instant::now();
        let order = epoch_order(cfg, n, epoch);
        report.begin(
            format!(
                "{} {} epoch {}/{}",
                cfg.name,
                cfg.what,
                epoch + 1,
                cfg.epochs
            ),
            n.div_ceil(batch) as u64,
        );
        let (mut sum, mut count) = (0.0, 0usize);
        for (i, ids) in order.chunks(batch).enumerate() {
            let (x, t) = rows(train, &Tensor::new(ids, &device)?)?;
            let l = loss(&forward(&x, true)?, &t)?;
            opt.backward_step(&l)?;
            sum += l.to_scalar::<f32>()? as f64;
            count += 1;
            report.step(
                i as u64 + 1,
                format!("{} loss {:.5}", cfg.what, sum / count as f64),
            );
            if stop.load(std::sync::atomic::Ordering::SeqCst) {
                break;
            }
        }
        report.end();
        let (val_loss, values) = validate_dense(val, batch, &forward, &loss, &metric)?;
        on_epoch(
            epoch,
            &DenseEpoch {
                train_loss: sum / count.max(1) as f64,
                val_loss,
                val_values: values,
                seconds: start.elapsed().as_secs_f64(),
            },
        );
        if stop.load(std::sync::atomic::Ordering::SeqCst) {
            break;
        }
    }
    Ok(())
}

/// The training rows of an epoch in the order seeded by `(seed, what, epoch)`.
fn epoch_order(cfg: &FitConfig, n: usize, epoch: usize) -> Vec<u32> {
    use rand::seq::SliceRandom;
    let mut order: Vec<u32> = (0..n as u32).collect();
    order.shuffle(&mut crate::rng::rng_for(
        cfg.seed,
        &format!("{}-order", cfg.what),
        epoch as u64,
    ));
    order
}

/// The mean loss over `val` in batches, and `metric`'s values at the first tap.
fn validate_dense(
    val: &DenseSet,
    batch: usize,
    forward: &impl Fn(&Tensor, bool) -> candle_core::Result<Vec<Tensor>>,
    loss: &impl Fn(&[Tensor], &[Tensor]) -> candle_core::Result<Tensor>,
    metric: &impl Fn(&Tensor, &Tensor) -> candle_core::Result<Vec<f32>>,
) -> Result<(f64, Vec<f32>)> {
    let (mut vl, mut vn, mut values) = (0.0, 0usize, Vec::new());
    let nv = val.inputs.dim(0)?;
    for s in (0..nv).step_by(batch) {
        let len = batch.min(nv - s);
        let x = val.inputs.narrow(0, s, len)?;
        let t: Vec<Tensor> = val
            .targets
            .iter()
            .map(|t| t.narrow(0, s, len))
            .collect::<candle_core::Result<_>>()?;
        let pred = forward(&x, false)?;
        vl += loss(&pred, &t)?.to_scalar::<f32>()? as f64 * len as f64;
        values.extend(metric(&pred[0], &t[0])?);
        vn += len;
    }
    Ok((vl / vn.max(1) as f64, values))
}
