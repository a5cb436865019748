//! 2D convolution as im2col + one gemm with a fused bias + LeakyReLU epilogue (a custom op with
//! a col2im backward). candle 0.11's CPU conv2d runs the paper FlowNetS at about 6x the 2-core
//! gemm roofline; this lowering puts each layer's work in one large matmul and measures about
//! 1.5x (side by side in `benches/inference.rs`, per layer in `benches/conv_layers.rs`).
//! Weights keep candle/PyTorch layout `(c_out, c_in, k, k)` and names.

use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;

/// How convolutions run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ConvImpl {
    /// A custom im2col kernel (with its col2im backward), then one matmul (default).
    #[default]
    Im2colGemm,
    /// candle's built-in conv2d.
    Candle,
}

/// Geometry of a square-kernel convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvSpec {
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Kernel side.
    pub k: usize,
    /// Stride.
    pub stride: usize,
    /// Zero padding on each side.
    pub padding: usize,
    /// With a bias term.
    pub bias: bool,
}

/// A square-kernel convolution with optional bias and an optional LeakyReLU fused after it.
#[derive(Debug, Clone)]
pub struct Conv2dLayer {
    weight: Tensor,
    bias: Option<Tensor>,
    k: usize,
    stride: usize,
    padding: usize,
    /// Slope of the LeakyReLU applied to the output (none: linear output).
    leaky_slope: Option<f32>,
    imp: ConvImpl,
}

impl Conv2dLayer {
    /// A convolution of `spec`; tensors `weight` (and `bias`) at `vb`, initialised as
    /// candle_nn::conv2d does.
    pub fn new(spec: ConvSpec, imp: ConvImpl, vb: VarBuilder) -> candle_core::Result<Self> {
        let ConvSpec {
            c_in,
            c_out,
            k,
            stride,
            padding,
            bias,
        } = spec;
        let weight = vb.get_with_hints(
            (c_out, c_in, k, k),
            "weight",
            candle_nn::init::DEFAULT_KAIMING_NORMAL,
        )?;
        let bias = if bias {
            let bound = 1.0 / (c_in as f64).sqrt();
            Some(vb.get_with_hints(
                c_out,
                "bias",
                candle_nn::Init::Uniform {
                    lo: -bound,
                    up: bound,
                },
            )?)
        } else {
            None
        };
        Ok(Self {
            weight,
            bias,
            k,
            stride,
            padding,
            leaky_slope: None,
            imp,
        })
    }

    /// The same convolution followed by `LeakyReLU(slope)`; with the im2col kernel the bias and
    /// the activation are applied while each chunk of the output is still in cache.
    pub fn with_leaky_relu(self, slope: f64) -> Self {
        Self {
            leaky_slope: Some(slope as f32),
            ..self
        }
    }

    /// Output spatial size for an input of `h x w`.
    pub fn output_hw(&self, h: usize, w: usize) -> (usize, usize) {
        (
            (h + 2 * self.padding - self.k) / self.stride + 1,
            (w + 2 * self.padding - self.k) / self.stride + 1,
        )
    }

    fn im2col_gemm(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (_, c, h, w) = x.dims4()?;
        let geo = Im2Col {
            k: self.k,
            stride: self.stride,
            padding: self.padding,
            c,
            h,
            w,
        };
        let op = ConvGemm {
            geo,
            c_out: self.weight.dim(0)?,
            chunk_floats: CONV_CHUNK_FLOATS,
            leaky_slope: self.leaky_slope,
        };
        let (x, weight) = (x.contiguous()?, self.weight.contiguous()?);
        match &self.bias {
            Some(bias) => x.apply_op3(&weight, &bias.contiguous()?, op),
            None => x.apply_op2(&weight, op),
        }
    }

    fn candle_conv(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mut y = x.conv2d(&self.weight, self.padding, self.stride, 1, 1)?;
        if let Some(bias) = &self.bias {
            y = y.broadcast_add(&bias.reshape((1, bias.dim(0)?, 1, 1))?)?;
        }
        match self.leaky_slope {
            Some(slope) => candle_nn::ops::leaky_relu(&y, slope as f64),
            None => Ok(y),
        }
    }
}

/// im2col as a candle custom op: `(B, C, H, W) -> (B, C*k*k, oh*ow)`, rows ordered
/// `(c, ky, kx)` like the weight ([`ConvGemm`]'s backward; its adjoint is [`Col2Im`]).
#[derive(Debug, Clone, Copy)]
struct Im2Col {
    k: usize,
    stride: usize,
    padding: usize,
    c: usize,
    h: usize,
    w: usize,
}

impl Im2Col {
    fn out_hw(&self) -> (usize, usize) {
        (
            (self.h + 2 * self.padding - self.k) / self.stride + 1,
            (self.w + 2 * self.padding - self.k) / self.stride + 1,
        )
    }

    /// Input row read by output row `oy` at kernel row `ky` (none in the padding).
    #[inline]
    fn input_row(&self, ky: usize, oy: usize) -> Option<usize> {
        (oy * self.stride + ky)
            .checked_sub(self.padding)
            .filter(|&iy| iy < self.h)
    }

    /// Output columns `ox0..ox1` whose input column at kernel column `kx` is inside the image
    /// (`ix = ox * stride + kx - padding` in `0..w`).
    fn valid_ox(&self, kx: usize, ow: usize) -> (usize, usize) {
        let s = self.stride;
        let ox0 = self.padding.saturating_sub(kx).div_ceil(s);
        let ox1 = (self.w + self.padding)
            .saturating_sub(kx)
            .div_ceil(s)
            .min(ow);
        (ox0.min(ox1), ox1)
    }

    /// Columns per phase row of [`Im2Col::split_columns`].
    fn phase_width(&self) -> usize {
        self.w.div_ceil(self.stride)
    }

    /// One image `(C, H, W)` with each row's columns regrouped by phase, laid out
    /// `(C, H, stride, phase_width)`: phase `ix % stride`, index `ix / stride`. The input columns
    /// one output row reads at a kernel column (`ox * stride + kx - padding`) then lie side by
    /// side, so building the columns is one slice copy per (channel, kernel cell, output row).
    /// At stride 1 this is the image itself; otherwise it is written into `buf` (grown as
    /// needed, cells past a row's end left as they are: they are never read).
    fn split_columns<'a>(&self, src: &'a [f32], buf: &'a mut Vec<f32>) -> &'a [f32] {
        use rayon::prelude::*;
        let s = self.stride;
        if s == 1 {
            return src;
        }
        let (w, wq) = (self.w, self.phase_width());
        let n = self.c * self.h * s * wq;
        if buf.len() < n {
            buf.resize(n, 0.0);
        }
        let out = &mut buf[..n];
        out.par_chunks_mut(s * wq)
            .zip(src.par_chunks(w))
            .for_each(|(dst, row)| {
                for (j, group) in row.chunks(s).enumerate() {
                    for (phase, v) in group.iter().enumerate() {
                        dst[phase * wq + j] = *v;
                    }
                }
            });
        out
    }

    /// The columns of output rows `r0..r1` of one image into `dst`, laid out
    /// `(C * k * k, (r1 - r0) * ow)` (padding cells zero); `split` is the image's
    /// [`Im2Col::split_columns`].
    fn im2col_rows(&self, split: &[f32], r0: usize, r1: usize, dst: &mut [f32]) {
        use rayon::prelude::*;
        let (_, ow) = self.out_hw();
        let (k, s, wq, lc) = (self.k, self.stride, self.phase_width(), (r1 - r0) * ow);
        let plane = self.h * s * wq;
        dst.par_chunks_mut(k * k * lc)
            .enumerate()
            .for_each(|(c, block)| {
                let src = &split[c * plane..(c + 1) * plane];
                for ky in 0..k {
                    for kx in 0..k {
                        let row = &mut block[(ky * k + kx) * lc..(ky * k + kx + 1) * lc];
                        let (ox0, ox1) = self.valid_ox(kx, ow);
                        // Input column of ox0 and where it sits in its phase row.
                        let ix0 = (ox0 * s + kx).saturating_sub(self.padding);
                        let (phase, j0) = (ix0 % s, ix0 / s);
                        for oy in r0..r1 {
                            // Every cell is written once: padding zeros, then the input.
                            let out_row = &mut row[(oy - r0) * ow..(oy - r0 + 1) * ow];
                            let Some(iy) = self.input_row(ky, oy) else {
                                out_row.fill(0.0);
                                continue;
                            };
                            out_row[..ox0].fill(0.0);
                            out_row[ox1..].fill(0.0);
                            if ox1 > ox0 {
                                let start = (iy * s + phase) * wq + j0;
                                out_row[ox0..ox1].copy_from_slice(&src[start..start + (ox1 - ox0)]);
                            }
                        }
                    }
                }
            });
    }
}

/// Largest column buffer of [`ConvGemm`], in floats (64 MB). Measured on the paper FlowNetS
/// (2 cores, buffer kept between calls): one gemm per layer is fastest (conv stack 96 ms with
/// whole-layer columns vs 103 ms with 8 MB chunks and 121 ms with 2 MB chunks), so chunking
/// only bounds the memory for larger inputs; at 256x512 every layer fits (conv2: 52 MB).
const CONV_CHUNK_FLOATS: usize = 16 << 20;

thread_local! {
    /// [`ConvGemm`]'s column buffer, kept between calls on this thread (at most
    /// [`CONV_CHUNK_FLOATS`]): a fresh buffer per layer costs its page faults every frame.
    static COLUMNS: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
    /// [`ConvGemm`]'s phase-split input ([`Im2Col::split_columns`]), kept the same way.
    static SPLIT: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
}

/// `conv2d(x, w) (+ bias) (-> LeakyReLU)` as im2col of as many output rows as fit in
/// [`CONV_CHUNK_FLOATS`] (a whole layer at the paper size) into a per-thread buffer kept between
/// calls, each chunk multiplied by the weights with `gemm` straight into its slice of the
/// output, then biased and activated in place while it is in cache.
/// Two inputs `(x, w)` as a [`candle_core::CustomOp2`], three `(x, w, bias)` as a
/// [`candle_core::CustomOp3`]. The backward pass goes through [`Im2Col`], [`Col2Im`] and
/// matmuls.
#[derive(Debug, Clone, Copy)]
struct ConvGemm {
    geo: Im2Col,
    c_out: usize,
    /// Column-buffer size in floats ([`CONV_CHUNK_FLOATS`]; smaller in tests).
    chunk_floats: usize,
    /// LeakyReLU slope of the fused activation (none: linear).
    leaky_slope: Option<f32>,
}

impl ConvGemm {
    fn forward(
        &self,
        x: &[f32],
        w: &[f32],
        bias: Option<&[f32]>,
        b: usize,
    ) -> candle_core::Result<(candle_core::CpuStorage, candle_core::Shape)> {
        let g = &self.geo;
        let (oh, ow) = g.out_hw();
        let (l, kk, plane) = (oh * ow, g.c * g.k * g.k, g.c * g.h * g.w);
        if w.len() != self.c_out * kk {
            candle_core::bail!(
                "conv weights have {} values, expected {}",
                w.len(),
                self.c_out * kk
            );
        }
        if let Some(bias) = bias.filter(|b| b.len() != self.c_out) {
            candle_core::bail!(
                "conv bias has {} values, expected {}",
                bias.len(),
                self.c_out
            );
        }
        let rows = (self.chunk_floats / (kk * ow).max(1)).clamp(1, oh.max(1));
        let mut out = vec![0f32; b * self.c_out * l];
        let (mut cols, mut split_buf) = (COLUMNS.take(), SPLIT.take());
        if cols.len() < kk * rows * ow {
            cols = vec![0f32; kk * rows * ow];
        }
        let threads = rayon::current_num_threads();
        for bi in 0..b {
            let split = g.split_columns(&x[bi * plane..(bi + 1) * plane], &mut split_buf);
            let image_out = &mut out[bi * self.c_out * l..(bi + 1) * self.c_out * l];
            for r0 in (0..oh).step_by(rows) {
                let r1 = (r0 + rows).min(oh);
                let lc = (r1 - r0) * ow;
                g.im2col_rows(split, r0, r1, &mut cols[..kk * lc]);
                let dst = &mut image_out[r0 * ow..];
                // dst (c_out x lc, row stride l) = w (c_out x kk) * cols (kk x lc).
                // SAFETY: every index the gemm touches is inside `dst`, `w` and `cols`:
                // rows < c_out with stride l (dst holds (c_out - 1) * l + lc from its start),
                // w is c_out * kk, cols is at least kk * lc.
                unsafe {
                    gemm::gemm(
                        self.c_out,
                        lc,
                        kk,
                        dst.as_mut_ptr(),
                        1,
                        l as isize,
                        false,
                        w.as_ptr(),
                        1,
                        kk as isize,
                        cols.as_ptr(),
                        1,
                        lc as isize,
                        1.0,
                        1.0,
                        false,
                        false,
                        false,
                        gemm::Parallelism::Rayon(threads),
                    );
                }
                // Epilogue while the chunk is in cache: bias, then the activation (slope 1:
                // none). Sequential: measured 0.7-0.9 ms for conv1's 2 M values where a rayon
                // pass right after the gemm took 4.4 ms.
                if bias.is_some() || self.leaky_slope.is_some() {
                    let slope = self.leaky_slope.unwrap_or(1.0);
                    image_out
                        .chunks_mut(l)
                        .enumerate()
                        .for_each(|(co, channel)| {
                            let b = bias.map_or(0.0, |b| b[co]);
                            // A select, not a branch: it vectorises and never mispredicts.
                            for v in &mut channel[r0 * ow..r0 * ow + lc] {
                                let y = *v + b;
                                *v = if y < 0.0 { y * slope } else { y };
                            }
                        });
                }
            }
        }
        COLUMNS.set(cols);
        SPLIT.set(split_buf);
        Ok((
            candle_core::CpuStorage::F32(out),
            candle_core::Shape::from((b, self.c_out, oh, ow)),
        ))
    }

    /// Gradients `(dx, dw, dbias)` from the output `y` and its gradient.
    fn backward(
        &self,
        x: &Tensor,
        w: &Tensor,
        y: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Tensor, Tensor, Tensor)> {
        let g = &self.geo;
        let b = x.dim(0)?;
        let (oh, ow) = g.out_hw();
        let kk = g.c * g.k * g.k;
        // Through the activation: the output's sign is the pre-activation's (slope > 0).
        let grad = match self.leaky_slope {
            Some(slope) => {
                // 1 where y >= 0, slope elsewhere.
                let slope = slope as f64;
                let factor = y
                    .ge(0f32)?
                    .to_dtype(y.dtype())?
                    .affine(1.0 - slope, slope)?;
                (grad * factor)?
            }
            None => grad.clone(),
        };
        let cols = x.contiguous()?.apply_op1_no_bwd(g)?; // (B, kk, L)
        let dy = grad.contiguous()?.reshape((b, self.c_out, oh * ow))?;
        let dbias = dy.sum(2)?.sum(0)?;
        let wmat = w.reshape((self.c_out, kk))?;
        let dw = dy
            .matmul(&cols.transpose(1, 2)?.contiguous()?)?
            .sum(0)?
            .reshape(w.dims())?;
        let dcols = wmat.t()?.contiguous()?.broadcast_matmul(&dy)?;
        let dx = dcols.contiguous()?.apply_op1_no_bwd(&Col2Im(*g))?;
        Ok((dx, dw, dbias))
    }
}

impl candle_core::CustomOp2 for ConvGemm {
    fn name(&self) -> &'static str {
        "conv2d_im2col_gemm"
    }

    fn cpu_fwd(
        &self,
        s1: &candle_core::CpuStorage,
        l1: &candle_core::Layout,
        s2: &candle_core::CpuStorage,
        l2: &candle_core::Layout,
    ) -> candle_core::Result<(candle_core::CpuStorage, candle_core::Shape)> {
        self.forward(f32_slice(s1, l1)?, f32_slice(s2, l2)?, None, l1.dims()[0])
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let (dx, dw, _) = self.backward(x, w, res, grad)?;
        Ok((Some(dx), Some(dw)))
    }
}

impl candle_core::CustomOp3 for ConvGemm {
    fn name(&self) -> &'static str {
        "conv2d_im2col_gemm_bias"
    }

    fn cpu_fwd(
        &self,
        s1: &candle_core::CpuStorage,
        l1: &candle_core::Layout,
        s2: &candle_core::CpuStorage,
        l2: &candle_core::Layout,
        s3: &candle_core::CpuStorage,
        l3: &candle_core::Layout,
    ) -> candle_core::Result<(candle_core::CpuStorage, candle_core::Shape)> {
        let bias = f32_slice(s3, l3)?;
        self.forward(
            f32_slice(s1, l1)?,
            f32_slice(s2, l2)?,
            Some(bias),
            l1.dims()[0],
        )
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _bias: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (dx, dw, dbias) = self.backward(x, w, res, grad)?;
        Ok((Some(dx), Some(dw), Some(dbias)))
    }
}

fn f32_slice<'a>(
    storage: &'a candle_core::CpuStorage,
    layout: &candle_core::Layout,
) -> candle_core::Result<&'a [f32]> {
    let data = storage.as_slice::<f32>()?;
    match layout.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("im2col/col2im need a contiguous input"),
    }
}

impl candle_core::CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "im2col"
    }

    fn cpu_fwd(
        &self,
        storage: &candle_core::CpuStorage,
        layout: &candle_core::Layout,
    ) -> candle_core::Result<(candle_core::CpuStorage, candle_core::Shape)> {
        let x = f32_slice(storage, layout)?;
        let b = layout.dims()[0];
        let (oh, ow) = self.out_hw();
        let (kk, plane, l) = (self.c * self.k * self.k, self.c * self.h * self.w, oh * ow);
        let mut out = vec![0f32; b * kk * l];
        let mut buf = Vec::new();
        for (bi, dst) in out.chunks_mut(kk * l).enumerate() {
            let split = self.split_columns(&x[bi * plane..(bi + 1) * plane], &mut buf);
            self.im2col_rows(split, 0, oh, dst);
        }
        Ok((
            candle_core::CpuStorage::F32(out),
            candle_core::Shape::from((b, kk, l)),
        ))
    }
}

/// The adjoint of [`Im2Col`]: sums column gradients back onto the input grid.
struct Col2Im(Im2Col);

impl candle_core::CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "col2im"
    }

    fn cpu_fwd(
        &self,
        storage: &candle_core::CpuStorage,
        layout: &candle_core::Layout,
    ) -> candle_core::Result<(candle_core::CpuStorage, candle_core::Shape)> {
        use rayon::prelude::*;
        let op = &self.0;
        let g = f32_slice(storage, layout)?;
        let b = layout.dims()[0];
        let (oh, ow) = op.out_hw();
        let (k, plane, l) = (op.k, op.h * op.w, oh * ow);
        let mut out = vec![0f32; b * op.c * plane];
        out.par_chunks_mut(plane).enumerate().for_each(|(bc, dst)| {
            let block = &g[bc * k * k * l..(bc + 1) * k * k * l];
            for ky in 0..k {
                for kx in 0..k {
                    let row = &block[(ky * k + kx) * l..(ky * k + kx + 1) * l];
                    let (ox0, ox1) = op.valid_ox(kx, ow);
                    for oy in 0..oh {
                        let Some(iy) = op.input_row(ky, oy) else {
                            continue;
                        };
                        let dst_row = &mut dst[iy * op.w..(iy + 1) * op.w];
                        let mut ix = ox0 * op.stride + kx - op.padding;
                        for v in &row[oy * ow + ox0..oy * ow + ox1] {
                            dst_row[ix] += v;
                            ix += op.stride;
                        }
                    }
                }
            }
        });
        Ok((
            candle_core::CpuStorage::F32(out),
            candle_core::Shape::from((b, op.c, op.h, op.w)),
        ))
    }
}

impl Module for Conv2dLayer {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        match self.imp {
            ConvImpl::Im2colGemm => self.im2col_gemm(x),
            ConvImpl::Candle => self.candle_conv(x),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};

    #[test]
    fn im2col_matches_candle_conv_for_all_strides_and_kernels() {
        let d = Device::Cpu;
        for (k, s, p, h, w) in [
            (7, 2, 3, 19, 23),
            (5, 2, 2, 16, 16),
            (3, 1, 1, 9, 14),
            (3, 2, 1, 8, 5),
            (3, 3, 1, 10, 11),
            (1, 1, 0, 4, 4),
        ] {
            for (bias, slope) in [
                (true, None),
                (false, None),
                (true, Some(0.1)),
                (false, Some(0.2)),
            ] {
                let varmap = candle_nn::VarMap::new();
                let vb = VarBuilder::from_varmap(&varmap, DType::F32, &d);
                let mut a = Conv2dLayer::new(
                    ConvSpec {
                        c_in: 3,
                        c_out: 5,
                        k,
                        stride: s,
                        padding: p,
                        bias,
                    },
                    ConvImpl::Im2colGemm,
                    vb.clone(),
                )
                .unwrap();
                if let Some(slope) = slope {
                    a = a.with_leaky_relu(slope);
                }
                let b = Conv2dLayer {
                    imp: ConvImpl::Candle,
                    ..a.clone()
                };
                let x = Tensor::randn(0f32, 1.0, (2, 3, h, w), &d).unwrap();
                let (ya, yb) = (a.forward(&x).unwrap(), b.forward(&x).unwrap());
                assert_eq!(ya.dims(), yb.dims());
                let diff = crate::model::max_abs_diff(&ya, &yb).unwrap();
                assert!(diff < 1e-4, "k{k} s{s} bias {bias} slope {slope:?}: {diff}");
            }
        }
    }

    #[test]
    fn chunked_conv_gemm_matches_candle_conv_for_any_chunk() {
        let d = Device::Cpu;
        let (k, stride, padding, h, w) = (5, 2, 2, 13, 11);
        let x = Tensor::randn(0f32, 1.0, (2, 3, h, w), &d).unwrap();
        let wt = Tensor::randn(0f32, 1.0, (4, 3, k, k), &d).unwrap();
        let want = x.conv2d(&wt, padding, stride, 1, 1).unwrap();
        let geo = Im2Col {
            k,
            stride,
            padding,
            c: 3,
            h,
            w,
        };
        let ow = geo.out_hw().1;
        // One output row per chunk, two, three (the last chunk shorter), all at once.
        for rows in [1, 2, 3, 100] {
            let op = ConvGemm {
                geo,
                c_out: 4,
                chunk_floats: 3 * k * k * ow * rows,
                leaky_slope: None,
            };
            let got = x.apply_op2(&wt, op).unwrap();
            let diff = crate::model::max_abs_diff(&got, &want).unwrap();
            assert!(diff < 1e-4, "{rows} rows per chunk: {diff}");
        }
    }

    #[test]
    fn im2col_backward_matches_candle_conv_gradients() {
        let d = Device::Cpu;
        let x =
            candle_core::Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, 3, 11, 9), &d).unwrap())
                .unwrap();
        let varmap = candle_nn::VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &d);
        let a = Conv2dLayer::new(
            ConvSpec {
                c_in: 3,
                c_out: 4,
                k: 5,
                stride: 2,
                padding: 2,
                bias: true,
            },
            ConvImpl::Im2colGemm,
            vb,
        )
        .unwrap()
        .with_leaky_relu(0.1);
        let b = Conv2dLayer {
            imp: ConvImpl::Candle,
            ..a.clone()
        };
        let w = Tensor::randn(0f32, 1.0, (2, 4, 6, 5), &d).unwrap();
        let ga = (a.forward(x.as_tensor()).unwrap() * &w)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let gb = (b.forward(x.as_tensor()).unwrap() * &w)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let bias = a.bias.as_ref().unwrap();
        for t in [x.as_tensor(), &a.weight, bias] {
            let diff = crate::model::max_abs_diff(ga.get(t).unwrap(), gb.get(t).unwrap()).unwrap();
            assert!(diff < 1e-3, "{diff}");
        }
    }
}
