//! A convolution's weight gradient straight from its input, without im2col columns.
//!
//! `dw[co, c, ky, kx] = sum over (oy, ox) of gy[co, oy, ox] * x[c, oy * s + ky - p, ox * s + kx - p]`.
//! On the zero-padded input split into its `s` column phases ([`padded_phases`]) the input
//! values one output row reads at kernel cell `(ky, kx)` lie side by side (phase `kx % s`,
//! from index `kx / s`), so each weight's sum is a dot product of contiguous rows. The kernel
//! keeps a block of 4 output channels x 3 kernel columns of such sums in 8-lane registers
//! (12 accumulators, enough to hide the fused multiply-add's latency; 4 output-gradient and 3
//! input loads per 12 fused multiply-adds), over blocks of 8 output rows whose data stays in the
//! first-level cache. The im2col path writes each
//! image's columns (3.6 MB for the compact FlowNetS's first layer, 12x its input) and reads
//! them again in a gemm with only `c_out` rows.
//!
//! The sums run in a fixed order (lanes over each row's columns, rows in order, then the lanes
//! in order), so the result repeats bit for bit; it differs from the gemm's in the last bits.

use super::Im2Col;

/// f32 lanes of one accumulator (an AVX register).
pub(super) const LANES: usize = 8;

/// Output rows per cache block.
const ROW_BLOCK: usize = 8;

/// Output channels per register block.
const CO_BLOCK: usize = 4;

/// Kernel columns per register block.
const KX_BLOCK: usize = 3;

/// Whether this CPU runs the direct kernel (AVX2 with FMA); elsewhere the weight gradient goes
/// through the columns.
pub(super) fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Size of one padded phase row: `ceil((W + 2p) / s)`.
pub(super) fn phase_width(geo: &Im2Col) -> usize {
    (geo.w + 2 * geo.padding).div_ceil(geo.stride)
}

/// One image `(C, H, W)` zero-padded by `p` on each side and split into its column phases,
/// laid out `(C, H + 2p, s, ceil((W + 2p) / s))` in `buf`: padded column `ix` sits in phase
/// `ix % s` at index `ix / s` (cells past a row's end are zero too).
pub(super) fn padded_phases<'a>(geo: &Im2Col, x: &[f32], buf: &'a mut Vec<f32>) -> &'a [f32] {
    let (p, s) = (geo.padding, geo.stride);
    let (hp, wq) = (geo.h + 2 * p, phase_width(geo));
    let row_len = s * wq;
    let n = geo.c * hp * row_len;
    if buf.len() < n + row_len {
        buf.resize(n + row_len, 0.0);
    }
    // The last row's worth of `buf` holds one padded input row before it is split.
    let (out, padded) = buf.split_at_mut(n);
    let padded = &mut padded[..row_len];
    padded.fill(0.0);
    for (c, plane) in out.chunks_exact_mut(hp * row_len).enumerate() {
        for (iyp, row) in plane.chunks_exact_mut(row_len).enumerate() {
            let Some(iy) = iyp.checked_sub(p).filter(|&iy| iy < geo.h) else {
                row.fill(0.0);
                continue;
            };
            let src = &x[(c * geo.h + iy) * geo.w..(c * geo.h + iy + 1) * geo.w];
            if s == 1 {
                row.copy_from_slice(padded);
                row[p..p + geo.w].copy_from_slice(src);
                continue;
            }
            padded[p..p + geo.w].copy_from_slice(src);
            if s == 2 {
                // The common stride as a plain deinterleave, which vectorises.
                let (even, odd) = row.split_at_mut(wq);
                for ((e, o), pair) in even
                    .iter_mut()
                    .zip(odd.iter_mut())
                    .zip(padded.chunks_exact(2))
                {
                    *e = pair[0];
                    *o = pair[1];
                }
            } else {
                for (j, group) in padded.chunks_exact(s).enumerate() {
                    for (phase, v) in group.iter().enumerate() {
                        row[phase * wq + j] = *v;
                    }
                }
            }
        }
    }
    &buf[..n]
}

/// Adds one image's weight gradient onto `lanes` (`(c_out, C, k, k, LANES)`: each weight's
/// sum spread over the lanes) and `tail` (`(c_out, C, k, k)`: the output columns past the last
/// full set of lanes), from its [`padded_phases`] and its output gradient `gy`
/// `(c_out, oh * ow)`. [`finish`] folds them into the gradient.
///
/// # Panics
/// If the buffers are shorter than the geometry needs, or the CPU lacks the kernel's
/// instructions ([`available`]).
pub(super) fn accumulate(
    geo: &Im2Col,
    c_out: usize,
    phases: &[f32],
    gy: &[f32],
    lanes: &mut [f32],
    tail: &mut [f32],
) {
    let (oh, ow) = geo.out_hw();
    let nw = c_out * geo.c * geo.k * geo.k;
    assert!(
        phases.len() >= geo.c * (geo.h + 2 * geo.padding) * geo.stride * phase_width(geo)
            && gy.len() >= c_out * oh * ow
            && lanes.len() >= nw * LANES
            && tail.len() >= nw,
        "direct conv weight gradient: operands too short"
    );
    assert!(
        available(),
        "direct conv weight gradient needs AVX2 and FMA"
    );
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the CPU has AVX2 and FMA (asserted); the asserts above bound every index the
    // kernel reads and writes (see `avx2::accumulate`).
    unsafe {
        avx2::accumulate(geo, c_out, phases, gy, lanes, tail)
    }
}

/// Adds the sums of [`accumulate`] onto `dw` `(c_out, C, k, k)`: each weight's lanes in order,
/// then its tail.
pub(super) fn finish(lanes: &[f32], tail: &[f32], dw: &mut [f32]) {
    for ((d, l), t) in dw.iter_mut().zip(lanes.chunks_exact(LANES)).zip(tail) {
        *d += l.iter().sum::<f32>() + t;
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{CO_BLOCK, Im2Col, KX_BLOCK, LANES, ROW_BLOCK};
    use std::arch::x86_64::{
        __m256, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_setzero_ps, _mm256_storeu_ps,
    };

    /// The operands of one register block.
    struct Block<'a> {
        geo: &'a Im2Col,
        phases: &'a [f32],
        gy: &'a [f32],
        /// Output rows `rows.0..rows.1`.
        rows: (usize, usize),
        c: usize,
        ky: usize,
        co0: usize,
        kx0: usize,
    }

    /// # Safety
    /// AVX2 and FMA present; `phases`, `gy`, `lanes`, `tail` at least as long as
    /// [`super::accumulate`] asserts.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn accumulate(
        geo: &Im2Col,
        c_out: usize,
        phases: &[f32],
        gy: &[f32],
        lanes: &mut [f32],
        tail: &mut [f32],
    ) {
        let (oh, _) = geo.out_hw();
        for r0 in (0..oh).step_by(ROW_BLOCK) {
            let rows = (r0, (r0 + ROW_BLOCK).min(oh));
            for c in 0..geo.c {
                for ky in 0..geo.k {
                    for co0 in (0..c_out).step_by(CO_BLOCK) {
                        for kx0 in (0..geo.k).step_by(KX_BLOCK) {
                            let b = Block {
                                geo,
                                phases,
                                gy,
                                rows,
                                c,
                                ky,
                                co0,
                                kx0,
                            };
                            let cb = CO_BLOCK.min(c_out - co0);
                            let kb = KX_BLOCK.min(geo.k - kx0);
                            // SAFETY: the caller's contract; the block lies inside the layer.
                            unsafe {
                                match (cb, kb) {
                                    (4, 3) => block::<4, 3>(&b, lanes, tail),
                                    (4, 2) => block::<4, 2>(&b, lanes, tail),
                                    (4, _) => block::<4, 1>(&b, lanes, tail),
                                    (3, 3) => block::<3, 3>(&b, lanes, tail),
                                    (3, 2) => block::<3, 2>(&b, lanes, tail),
                                    (3, _) => block::<3, 1>(&b, lanes, tail),
                                    (2, 3) => block::<2, 3>(&b, lanes, tail),
                                    (2, 2) => block::<2, 2>(&b, lanes, tail),
                                    (2, _) => block::<2, 1>(&b, lanes, tail),
                                    (_, 3) => block::<1, 3>(&b, lanes, tail),
                                    (_, 2) => block::<1, 2>(&b, lanes, tail),
                                    _ => block::<1, 1>(&b, lanes, tail),
                                }
                            }
                        }
                    }
                }
            }
        }
    }

    /// `CB` output channels x `KB` kernel columns of one (input channel, kernel row) over the
    /// block's output rows.
    ///
    /// # Safety
    /// As [`accumulate`]; `co0 + CB <= c_out`, `kx0 + KB <= k`.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn block<const CB: usize, const KB: usize>(
        b: &Block<'_>,
        lanes: &mut [f32],
        tail: &mut [f32],
    ) {
        let g = b.geo;
        let (oh, ow) = g.out_hw();
        let (k, s, l) = (g.k, g.stride, oh * ow);
        let (hp, wq) = (g.h + 2 * g.padding, super::phase_width(g));
        let full = ow / LANES * LANES;
        let weight = |co: usize, kx: usize| ((co * g.c + b.c) * k + b.ky) * k + kx;
        let mut acc = [[_mm256_setzero_ps(); KB]; CB];
        for (i, row) in acc.iter_mut().enumerate() {
            for (j, a) in row.iter_mut().enumerate() {
                // SAFETY: weight index < c_out * C * k * k; lanes holds LANES per weight.
                *a = unsafe {
                    _mm256_loadu_ps(lanes.as_ptr().add(weight(b.co0 + i, b.kx0 + j) * LANES))
                };
            }
        }
        let (phases, gy) = (b.phases.as_ptr(), b.gy.as_ptr());
        for oy in b.rows.0..b.rows.1 {
            let iy = oy * s + b.ky;
            // Input row of kernel column kx0 + j: phase (kx0 + j) % s, from (kx0 + j) / s; it
            // holds every index up to (ow - 1) + (k - 1) / s < wq.
            let input: [usize; KB] = std::array::from_fn(|j| {
                ((b.c * hp + iy) * s + (b.kx0 + j) % s) * wq + (b.kx0 + j) / s
            });
            let grad: [usize; CB] = std::array::from_fn(|i| (b.co0 + i) * l + oy * ow);
            let mut ox = 0;
            while ox < full {
                // SAFETY: ox + LANES <= ow; the rows' bounds above.
                unsafe {
                    let p: [__m256; KB] =
                        std::array::from_fn(|j| _mm256_loadu_ps(phases.add(input[j] + ox)));
                    for (i, row) in acc.iter_mut().enumerate() {
                        let gv = _mm256_loadu_ps(gy.add(grad[i] + ox));
                        for (j, a) in row.iter_mut().enumerate() {
                            *a = _mm256_fmadd_ps(gv, p[j], *a);
                        }
                    }
                }
                ox += LANES;
            }
            for ox in full..ow {
                for i in 0..CB {
                    for j in 0..KB {
                        // SAFETY: ox < ow; the rows' bounds above.
                        unsafe {
                            tail[weight(b.co0 + i, b.kx0 + j)] +=
                                *gy.add(grad[i] + ox) * *phases.add(input[j] + ox);
                        }
                    }
                }
            }
        }
        for (i, row) in acc.iter().enumerate() {
            for (j, a) in row.iter().enumerate() {
                // SAFETY: as the loads.
                unsafe {
                    _mm256_storeu_ps(
                        lanes.as_mut_ptr().add(weight(b.co0 + i, b.kx0 + j) * LANES),
                        *a,
                    )
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The weight gradient as the definition's sum, in f64.
    fn reference(geo: &Im2Col, c_out: usize, x: &[f32], gy: &[f32]) -> Vec<f64> {
        let (oh, ow) = geo.out_hw();
        let (k, s, p) = (geo.k, geo.stride, geo.padding as isize);
        let mut dw = vec![0f64; c_out * geo.c * k * k];
        for co in 0..c_out {
            for c in 0..geo.c {
                for ky in 0..k {
                    for kx in 0..k {
                        let mut sum = 0f64;
                        for oy in 0..oh {
                            for ox in 0..ow {
                                let iy = (oy * s + ky) as isize - p;
                                let ix = (ox * s + kx) as isize - p;
                                if iy < 0 || ix < 0 || iy >= geo.h as isize || ix >= geo.w as isize
                                {
                                    continue;
                                }
                                let xv = x[(c * geo.h + iy as usize) * geo.w + ix as usize];
                                sum += gy[co * oh * ow + oy * ow + ox] as f64 * xv as f64;
                            }
                        }
                        dw[((co * geo.c + c) * k + ky) * k + kx] = sum;
                    }
                }
            }
        }
        dw
    }

    #[test]
    fn direct_weight_gradient_matches_the_definition() {
        if !available() {
            eprintln!("no AVX2 + FMA here: the direct kernel does not run");
            return;
        }
        use rand::Rng;
        let mut rng = crate::rng::rng_for(7, "direct conv test", 0);
        // Strides 1-3, kernels 1-7, output widths with and without a tail past the lanes,
        // channel counts that leave partial register blocks.
        for (c, c_out, k, stride, padding, h, w) in [
            (6, 8, 7, 2, 3, 20, 48),
            (3, 5, 5, 2, 2, 13, 37),
            (2, 3, 3, 1, 1, 9, 21),
            (4, 6, 3, 3, 1, 16, 40),
            (1, 1, 1, 1, 0, 5, 7),
            (2, 9, 4, 2, 1, 12, 34),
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
            let mut draw =
                |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect() };
            let (x1, x2) = (draw(c * h * w), draw(c * h * w));
            let (g1, g2) = (draw(c_out * oh * ow), draw(c_out * oh * ow));
            let nw = c_out * c * k * k;
            let (mut lanes, mut tail, mut buf) =
                (vec![0f32; nw * LANES], vec![0f32; nw], Vec::new());
            for (x, g) in [(&x1, &g1), (&x2, &g2)] {
                let phases = padded_phases(&geo, x, &mut buf);
                accumulate(&geo, c_out, phases, g, &mut lanes, &mut tail);
            }
            let mut dw = vec![0f32; nw];
            finish(&lanes, &tail, &mut dw);
            let (r1, r2) = (
                reference(&geo, c_out, &x1, &g1),
                reference(&geo, c_out, &x2, &g2),
            );
            for (i, d) in dw.iter().enumerate() {
                let want = r1[i] + r2[i];
                assert!(
                    (*d as f64 - want).abs() < 1e-4 * (1.0 + want.abs()),
                    "c{c} c_out{c_out} k{k} s{stride} {h}x{w}, weight {i}: {d} vs {want}"
                );
            }
        }
    }
}
