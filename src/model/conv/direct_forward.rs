//! A convolution's output straight from its input, without im2col columns, for layers of a
//! shallow sum: one image's large layers spread over the threads (the paper-sized FlowNetS's
//! first layer) and a training batch's images one per thread (the compact encoder's first four
//! layers).
//!
//! `y[co, oy, ox] = b[co] + sum over (c, ky, kx) of w[co, c, ky, kx] * x[c, oy * s + ky - p, ox * s + kx - p]`.
//! On the zero-padded input split into its `s` column phases
//! ([`super::direct::padded_phases`]) the inputs that 8 neighbouring outputs of one row read
//! at kernel cell `(ky, kx)` lie side by side (phase `kx % s`, from `ox + kx / s`), so the
//! kernel keeps 6 output channels x 16 output columns in 12 registers and adds, per kernel
//! cell, 2 input loads times 6 broadcast weights (the block's weights interleaved, so that one
//! cell's 6 are side by side). Column blocks run outside the channel blocks, so a block's
//! inputs stay in the first-level cache while every channel block reads them. The gemm path's
//! columns for the paper conv1 are 38 MB per image (49x the input) and its gemm has only 64
//! rows over a depth of 294, where `gemm` ran at 40-46 GFLOP/s per core on a Zen 2.
//!
//! Each output is one fused multiply-add chain over `(c, ky, kx)` in order, so the result
//! repeats bit for bit. That is the columns' order: where the gemm sums a layer's whole depth
//! in one block the bits are the gemm's (the compact encoder's layers, up to 400 terms, on a
//! Zen 2); deeper, they differ in the last bits.

use super::Im2Col;
use super::direct::{LANES, phase_width};

/// Output channels per register block.
const CO_BLOCK: usize = 6;

/// 8-lane vectors of output columns per register block.
const VECTORS: usize = 2;

/// Widest kernel the direct forward runs ([`super::ConvGemm::rows_on_threads`] asks).
pub(super) const MAX_K: usize = 11;

/// The weights `w` `(c_out, kk)` (`kk = C * k * k`) as [`forward_rows`] reads them: each
/// block of [`CO_BLOCK`] channels interleaved, so that one kernel cell's weights of the block
/// are side by side (`packed[co0 * kk + t * cb + j]`, `cb` the block's channels).
///
/// # Panics
/// If `w` holds fewer than `c_out * kk` values.
pub(super) fn pack_weights(c_out: usize, kk: usize, w: &[f32]) -> Vec<f32> {
    let mut packed = vec![0f32; c_out * kk];
    for co0 in (0..c_out).step_by(CO_BLOCK) {
        let cb = CO_BLOCK.min(c_out - co0);
        for t in 0..kk {
            for j in 0..cb {
                packed[co0 * kk + t * cb + j] = w[(co0 + j) * kk + t];
            }
        }
    }
    packed
}

/// Writes output rows `rows.0..rows.1` of one image into `out` `(c_out, oh * ow)`, bias and
/// LeakyReLU (`slope`; 1: none) included, from the image's [`super::direct::padded_phases`]
/// and the weights `(c_out, C, k, k)` as [`pack_weights`] lays them out.
///
/// # Safety
/// `out` points at `c_out * oh * ow` writable values that nothing reads or writes during the
/// call except other calls for disjoint row ranges.
///
/// # Panics
/// If `phases`, `packed` or `bias` are shorter than the geometry needs, or the CPU lacks AVX2 and
/// FMA ([`super::direct::available`]).
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn forward_rows(
    geo: &Im2Col,
    c_out: usize,
    phases: &[f32],
    packed: &[f32],
    bias: Option<&[f32]>,
    slope: f32,
    rows: (usize, usize),
    out: *mut f32,
) {
    let (oh, ow) = geo.out_hw();
    assert!(
        phases.len() >= geo.c * (geo.h + 2 * geo.padding) * geo.stride * phase_width(geo)
            && packed.len() >= c_out * geo.c * geo.k * geo.k
            && bias.is_none_or(|b| b.len() >= c_out)
            && rows.0 <= rows.1
            && rows.1 <= oh
            && geo.k <= MAX_K
            && (ow - 1) + (geo.k - 1) / geo.stride < phase_width(geo),
        "direct conv forward: operands too short"
    );
    assert!(
        super::direct::available(),
        "direct conv forward needs AVX2 and FMA"
    );
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the CPU has AVX2 and FMA (asserted); the asserts above bound every index the
    // kernel reads; the caller's contract covers `out`.
    unsafe {
        avx2::forward_rows(geo, c_out, phases, packed, bias, slope, rows, out)
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{CO_BLOCK, Im2Col, LANES, MAX_K, VECTORS};
    use std::arch::x86_64::{
        __m256, _mm256_add_ps, _mm256_blendv_ps, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_mul_ps,
        _mm256_set1_ps, _mm256_setzero_ps, _mm256_storeu_ps,
    };

    /// One register block's operands: output row `oy`, channels `co0..`, columns `ox0..`.
    struct Block<'a> {
        geo: &'a Im2Col,
        phases: *const f32,
        /// The block's channels' weights interleaved: `(C * k * k, CB)`.
        packed: *const f32,
        /// Offset of each kernel column in a padded-phase row.
        off: &'a [usize; MAX_K],
        bias: Option<&'a [f32]>,
        slope: f32,
        out: *mut f32,
        oy: usize,
        co0: usize,
        ox0: usize,
    }

    /// # Safety
    /// As [`super::forward_rows`], whose asserts hold.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn forward_rows(
        geo: &Im2Col,
        c_out: usize,
        phases: &[f32],
        packed: &[f32],
        bias: Option<&[f32]>,
        slope: f32,
        rows: (usize, usize),
        out: *mut f32,
    ) {
        let (_, ow) = geo.out_hw();
        let (k, s) = (geo.k, geo.stride);
        let kk = geo.c * k * k;
        // Offset of kernel column kx in a padded-phase row: phase kx % s, from kx / s (inside
        // the row: (ow - 1) + (k - 1) / s < wq, asserted).
        let mut off = [0usize; MAX_K];
        for (kx, o) in off.iter_mut().enumerate().take(k) {
            *o = (kx % s) * super::phase_width(geo) + kx / s;
        }
        let step = VECTORS * LANES;
        for oy in rows.0..rows.1 {
            // Column blocks outside the channel blocks: a block's inputs (C * k rows of
            // `step` values and the kernel's reach) stay in the first-level cache while every
            // channel block reads them.
            let mut ox0 = 0;
            while ox0 < ow {
                let width = if ow - ox0 >= step {
                    step
                } else if ow - ox0 >= LANES {
                    LANES
                } else {
                    ow - ox0
                };
                for co0 in (0..c_out).step_by(CO_BLOCK) {
                    let b = Block {
                        geo,
                        phases: phases.as_ptr(),
                        packed: packed[co0 * kk..].as_ptr(),
                        off: &off,
                        bias,
                        slope,
                        out,
                        oy,
                        co0,
                        ox0,
                    };
                    let cb = CO_BLOCK.min(c_out - co0);
                    // SAFETY: the caller's contract; every block lies inside the layer.
                    unsafe {
                        match (cb, width == step, width >= LANES) {
                            (6, true, _) => block::<6, VECTORS>(&b),
                            (5, true, _) => block::<5, VECTORS>(&b),
                            (4, true, _) => block::<4, VECTORS>(&b),
                            (3, true, _) => block::<3, VECTORS>(&b),
                            (2, true, _) => block::<2, VECTORS>(&b),
                            (_, true, _) => block::<1, VECTORS>(&b),
                            (6, _, true) => block::<6, 1>(&b),
                            (5, _, true) => block::<5, 1>(&b),
                            (4, _, true) => block::<4, 1>(&b),
                            (3, _, true) => block::<3, 1>(&b),
                            (2, _, true) => block::<2, 1>(&b),
                            (_, _, true) => block::<1, 1>(&b),
                            _ => {
                                for j in 0..cb {
                                    for ox in ox0..ow {
                                        let y = super::super::leaky(one(&b, cb, j, ox), slope);
                                        *b.out.add(((co0 + j) * geo.out_hw().0 + oy) * ow + ox) = y;
                                    }
                                }
                            }
                        }
                    }
                }
                ox0 += width;
            }
        }
    }

    /// Index of padded-phase row `iy` of channel `c`, phase 0, column 0.
    #[inline(always)]
    fn row_start(g: &Im2Col, c: usize, iy: usize) -> usize {
        let (hp, wq) = (g.h + 2 * g.padding, super::phase_width(g));
        (c * hp + iy) * g.stride * wq
    }

    /// `CB` output channels x `NV` vectors of 8 output columns.
    ///
    /// # Safety
    /// As [`forward_rows`]; `co0 + CB <= c_out`, `ox0 + NV * LANES <= ow`.
    #[target_feature(enable = "avx2,fma")]
    // Index loops over the accumulators: LLVM kept them in registers this way; zipped
    // iterators over the arrays measured slower (the accumulators moved between registers
    // every kernel cell).
    #[allow(clippy::needless_range_loop)]
    unsafe fn block<const CB: usize, const NV: usize>(b: &Block<'_>) {
        let g = b.geo;
        let (oh, ow) = g.out_hw();
        let (k, s) = (g.k, g.stride);
        let mut acc = [[_mm256_setzero_ps(); NV]; CB];
        let mut wp = b.packed;
        for c in 0..g.c {
            for ky in 0..k {
                let row = b
                    .phases
                    .wrapping_add(row_start(g, c, b.oy * s + ky) + b.ox0);
                for &o in &b.off[..k] {
                    // SAFETY: the row bounds above; `wp` walks the block's C * k * k * CB
                    // packed weights once.
                    unsafe {
                        let v: [__m256; NV] =
                            std::array::from_fn(|i| _mm256_loadu_ps(row.add(o + i * LANES)));
                        for j in 0..CB {
                            let wv = _mm256_set1_ps(*wp.add(j));
                            for i in 0..NV {
                                acc[j][i] = _mm256_fmadd_ps(wv, v[i], acc[j][i]);
                            }
                        }
                        wp = wp.add(CB);
                    }
                }
            }
        }
        let slope = _mm256_set1_ps(b.slope);
        for (j, a) in acc.iter().enumerate() {
            let co = b.co0 + j;
            let bias = _mm256_set1_ps(b.bias.map_or(0.0, |bias| bias[co]));
            for (i, ai) in a.iter().enumerate() {
                let y = _mm256_add_ps(*ai, bias);
                // The sign bit picks y * slope: the scalar path's `y < 0.0` select.
                let y = _mm256_blendv_ps(y, _mm256_mul_ps(y, slope), y);
                // SAFETY: co < c_out, oy < oh, ox0 + (i + 1) * LANES <= ow.
                unsafe {
                    _mm256_storeu_ps(b.out.add(co * oh * ow + b.oy * ow + b.ox0 + i * LANES), y);
                }
            }
        }
    }

    /// Output channel `co0 + j` of `cb` at column `ox` (before the activation), in the
    /// vector blocks' order: the tail columns.
    ///
    /// # Safety
    /// As [`forward_rows`]; `j < cb`, `ox < ow`.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn one(b: &Block<'_>, cb: usize, j: usize, ox: usize) -> f32 {
        let g = b.geo;
        let (k, s) = (g.k, g.stride);
        let mut sum = 0f32;
        let mut t = 0;
        for c in 0..g.c {
            for ky in 0..k {
                let row = row_start(g, c, b.oy * s + ky) + ox;
                for &o in &b.off[..k] {
                    // SAFETY: as in `block`.
                    unsafe {
                        let x = *b.phases.add(row + o);
                        sum = b.packed.add(t * cb + j).read().mul_add(x, sum);
                    }
                    t += 1;
                }
            }
        }
        sum + b.bias.map_or(0.0, |bias| bias[b.co0 + j])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn direct_forward_matches_candle_conv() {
        if !super::super::direct::available() {
            eprintln!("no AVX2 + FMA here: the direct kernel does not run");
            return;
        }
        use candle_core::{Device, Tensor};
        let d = Device::Cpu;
        // Strides 1-3, kernels 1-7, output widths with full blocks, single vectors and scalar
        // tails, channel counts that leave partial register blocks.
        for (c, c_out, k, stride, padding, h, w) in [
            (6, 8, 7, 2, 3, 20, 120),
            (3, 5, 5, 2, 2, 13, 37),
            (2, 3, 3, 1, 1, 9, 61),
            (4, 6, 3, 3, 1, 16, 40),
            (1, 1, 1, 1, 0, 5, 7),
        ] {
            let geo = Im2Col {
                k,
                stride,
                padding,
                c,
                h,
                w,
            };
            let (oh, ow) = geo.out_hw();
            let x = Tensor::randn(0f32, 1.0, (1, c, h, w), &d).unwrap();
            let wt = Tensor::randn(0f32, 1.0, (c_out, c, k, k), &d).unwrap();
            let bias = Tensor::randn(0f32, 1.0, c_out, &d).unwrap();
            let want = x
                .conv2d(&wt, padding, stride, 1, 1)
                .unwrap()
                .broadcast_add(&bias.reshape((1, c_out, 1, 1)).unwrap())
                .unwrap();
            let want = candle_nn::ops::leaky_relu(&want, 0.1).unwrap();
            let want: Vec<f32> = want.flatten_all().unwrap().to_vec1().unwrap();
            let xs: Vec<f32> = x.flatten_all().unwrap().to_vec1().unwrap();
            let ws: Vec<f32> = wt.flatten_all().unwrap().to_vec1().unwrap();
            let packed = pack_weights(c_out, c * k * k, &ws);
            let bs: Vec<f32> = bias.to_vec1().unwrap();
            let mut buf = Vec::new();
            let phases = super::super::direct::padded_phases(&geo, &xs, &mut buf);
            let mut got = vec![f32::NAN; c_out * oh * ow];
            // Two row ranges, as two threads would write them.
            let mid = oh / 2;
            for rows in [(0, mid), (mid, oh)] {
                // SAFETY: `got` holds c_out * oh * ow values; the calls run one after another.
                unsafe {
                    forward_rows(
                        &geo,
                        c_out,
                        phases,
                        &packed,
                        Some(&bs),
                        0.1,
                        rows,
                        got.as_mut_ptr(),
                    )
                };
            }
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                assert!(
                    (g - w).abs() < 1e-4 * (1.0 + w.abs()),
                    "c{c} c_out{c_out} k{k} s{stride} {h}x{w}, output {i}: {g} vs {w}"
                );
            }
        }
    }
}
