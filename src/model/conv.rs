//! 2D convolution as im2col + one gemm (a custom op with a col2im backward). candle 0.11's
//! CPU conv2d (tiled im2col) runs the paper FlowNetS at about 11x the gemm roofline on 2 cores;
//! this lowering puts the work in a single large matmul per layer (measured side by side in
//! `benches/inference.rs`). Weights keep candle/PyTorch layout `(c_out, c_in, k, k)` and names.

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

/// A square-kernel convolution with optional bias.
#[derive(Debug, Clone)]
pub struct Conv2dLayer {
    weight: Tensor,
    bias: Option<Tensor>,
    k: usize,
    stride: usize,
    padding: usize,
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
            imp,
        })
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
        let c_out = self.weight.dim(0)?;
        let y = x.contiguous()?.apply_op2(
            &self.weight.contiguous()?,
            ConvGemm {
                geo,
                c_out,
                chunk_floats: CONV_CHUNK_FLOATS,
            },
        )?;
        match &self.bias {
            Some(bias) => y.broadcast_add(&bias.reshape((1, c_out, 1, 1))?),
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
}

impl Im2Col {
    /// The columns of output rows `r0..r1` of one image `(C, H, W)` into `dst`, laid out
    /// `(C * k * k, (r1 - r0) * ow)` (padding cells zero).
    fn im2col_rows(&self, src: &[f32], r0: usize, r1: usize, dst: &mut [f32]) {
        use rayon::prelude::*;
        let (_, ow) = self.out_hw();
        let (k, plane, lc) = (self.k, self.h * self.w, (r1 - r0) * ow);
        dst.par_chunks_mut(k * k * lc)
            .enumerate()
            .for_each(|(c, block)| {
                let src = &src[c * plane..(c + 1) * plane];
                for ky in 0..k {
                    for kx in 0..k {
                        let row = &mut block[(ky * k + kx) * lc..(ky * k + kx + 1) * lc];
                        let (ox0, ox1) = self.valid_ox(kx, ow);
                        for oy in r0..r1 {
                            // Every cell is written once: padding zeros, then the input.
                            let out_row = &mut row[(oy - r0) * ow..(oy - r0 + 1) * ow];
                            let Some(iy) = self.input_row(ky, oy) else {
                                out_row.fill(0.0);
                                continue;
                            };
                            out_row[..ox0].fill(0.0);
                            out_row[ox1..].fill(0.0);
                            let src_row = &src[iy * self.w..(iy + 1) * self.w];
                            let mut ix = ox0 * self.stride + kx - self.padding;
                            for d in &mut out_row[ox0..ox1] {
                                *d = src_row[ix];
                                ix += self.stride;
                            }
                        }
                    }
                }
            });
    }
}

/// Column-buffer size of [`ConvGemm`], in floats (8 MB): enough output rows per gemm for the
/// gemm to run near its peak, small enough to stay allocated once per call.
const CONV_CHUNK_FLOATS: usize = 2 << 20;

/// `conv2d(x, w)` without bias as im2col of a few output rows at a time into one reused buffer,
/// each chunk multiplied by the weights with `gemm` straight into its slice of the output. The
/// first layers' full column matrices (38 and 52 MB for the paper FlowNetS) are never built.
/// The backward pass goes through [`Im2Col`], [`Col2Im`] and matmuls.
#[derive(Debug, Clone, Copy)]
struct ConvGemm {
    geo: Im2Col,
    c_out: usize,
    /// Column-buffer size in floats ([`CONV_CHUNK_FLOATS`]; smaller in tests).
    chunk_floats: usize,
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
        let (x, w) = (f32_slice(s1, l1)?, f32_slice(s2, l2)?);
        let g = &self.geo;
        let b = l1.dims()[0];
        let (oh, ow) = g.out_hw();
        let (l, kk, plane) = (oh * ow, g.c * g.k * g.k, g.c * g.h * g.w);
        if w.len() != self.c_out * kk {
            candle_core::bail!(
                "conv weights have {} values, expected {}",
                w.len(),
                self.c_out * kk
            );
        }
        let rows = (self.chunk_floats / (kk * ow).max(1)).clamp(1, oh.max(1));
        let mut out = vec![0f32; b * self.c_out * l];
        let mut cols = vec![0f32; kk * rows * ow];
        let threads = rayon::current_num_threads();
        for bi in 0..b {
            for r0 in (0..oh).step_by(rows) {
                let r1 = (r0 + rows).min(oh);
                let lc = (r1 - r0) * ow;
                g.im2col_rows(
                    &x[bi * plane..(bi + 1) * plane],
                    r0,
                    r1,
                    &mut cols[..kk * lc],
                );
                let dst = &mut out[bi * self.c_out * l + r0 * ow..];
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
                        0.0,
                        1.0,
                        false,
                        false,
                        false,
                        gemm::Parallelism::Rayon(threads),
                    );
                }
            }
        }
        Ok((
            candle_core::CpuStorage::F32(out),
            candle_core::Shape::from((b, self.c_out, oh, ow)),
        ))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let g = &self.geo;
        let b = x.dim(0)?;
        let (oh, ow) = g.out_hw();
        let kk = g.c * g.k * g.k;
        let cols = x.contiguous()?.apply_op1_no_bwd(g)?; // (B, kk, L)
        let dy = grad.contiguous()?.reshape((b, self.c_out, oh * ow))?;
        let wmat = w.reshape((self.c_out, kk))?;
        let dw = dy
            .matmul(&cols.transpose(1, 2)?.contiguous()?)?
            .sum(0)?
            .reshape(w.dims())?;
        let dcols = wmat.t()?.contiguous()?.broadcast_matmul(&dy)?;
        let dx = dcols.contiguous()?.apply_op1_no_bwd(&Col2Im(*g))?;
        Ok((Some(dx), Some(dw)))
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
        for (bi, dst) in out.chunks_mut(kk * l).enumerate() {
            self.im2col_rows(&x[bi * plane..(bi + 1) * plane], 0, oh, dst);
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
            ConvImpl::Candle => {
                let y = x.conv2d(&self.weight, self.padding, self.stride, 1, 1)?;
                match &self.bias {
                    Some(bias) => y.broadcast_add(&bias.reshape((1, bias.dim(0)?, 1, 1))?),
                    None => Ok(y),
                }
            }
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
            (1, 1, 0, 4, 4),
        ] {
            let varmap = candle_nn::VarMap::new();
            let vb = VarBuilder::from_varmap(&varmap, DType::F32, &d);
            let a = Conv2dLayer::new(
                ConvSpec {
                    c_in: 3,
                    c_out: 5,
                    k,
                    stride: s,
                    padding: p,
                    bias: true,
                },
                ConvImpl::Im2colGemm,
                vb.clone(),
            )
            .unwrap();
            let b = Conv2dLayer {
                imp: ConvImpl::Candle,
                ..a.clone()
            };
            let x = Tensor::randn(0f32, 1.0, (2, 3, h, w), &d).unwrap();
            let (ya, yb) = (a.forward(&x).unwrap(), b.forward(&x).unwrap());
            assert_eq!(ya.dims(), yb.dims());
            let diff = crate::model::max_abs_diff(&ya, &yb).unwrap();
            assert!(diff < 1e-4, "k{k} s{s}: {diff}");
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
        .unwrap();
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
        for t in [x.as_tensor(), &a.weight] {
            let diff = crate::model::max_abs_diff(ga.get(t).unwrap(), gb.get(t).unwrap()).unwrap();
            assert!(diff < 1e-3, "{diff}");
        }
    }
}
