//! Max pooling with any kernel, stride and padding, and its gradient (candle's own
//! `max_pool2d` has no backward pass unless the kernel equals the stride, and ResNet's stem
//! pools 3x3 with stride 2). Padding cells never win, as PyTorch pads with `-inf`.

use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};

/// `MaxPool2d(kernel, stride, padding)` over `(B, C, H, W)` f32 tensors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MaxPool2d {
    /// Kernel size.
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// Padding on every side.
    pub padding: usize,
}

impl MaxPool2d {
    fn out_len(&self, n: usize) -> usize {
        (n + 2 * self.padding).saturating_sub(self.kernel) / self.stride + 1
    }

    /// For every output cell of one `(h, w)` plane, the flat input index of its maximum.
    fn argmax_plane(&self, plane: &[f32], h: usize, w: usize) -> Vec<usize> {
        let (oh, ow) = (self.out_len(h), self.out_len(w));
        let mut out = Vec::with_capacity(oh * ow);
        for oy in 0..oh {
            for ox in 0..ow {
                let (mut best, mut at) = (f32::NEG_INFINITY, usize::MAX);
                for ky in 0..self.kernel {
                    let Some(iy) = (oy * self.stride + ky).checked_sub(self.padding) else {
                        continue;
                    };
                    if iy >= h {
                        continue;
                    }
                    for kx in 0..self.kernel {
                        let Some(ix) = (ox * self.stride + kx).checked_sub(self.padding) else {
                            continue;
                        };
                        if ix >= w {
                            continue;
                        }
                        let v = plane[iy * w + ix];
                        // `>` keeps the first maximum, as PyTorch does; NaN propagates.
                        if v > best || at == usize::MAX || v.is_nan() {
                            best = v;
                            at = iy * w + ix;
                        }
                    }
                }
                out.push(at);
            }
        }
        out
    }

    /// Pools `x`.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        x.contiguous()?.apply_op1(*self)
    }
}

fn dims4(layout: &Layout) -> candle_core::Result<(usize, usize, usize, usize)> {
    match layout.dims() {
        &[b, c, h, w] => Ok((b, c, h, w)),
        d => candle_core::bail!("max_pool2d expects (B, C, H, W), got {d:?}"),
    }
}

impl CustomOp1 for MaxPool2d {
    fn name(&self) -> &'static str {
        "max_pool2d_padded"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        use rayon::prelude::*;
        let (b, c, h, w) = dims4(layout)?;
        let Some((s, e)) = layout.contiguous_offsets() else {
            candle_core::bail!("max_pool2d needs a contiguous input")
        };
        let x = &storage.as_slice::<f32>()?[s..e];
        let (oh, ow) = (self.out_len(h), self.out_len(w));
        let mut out = vec![0f32; b * c * oh * ow];
        out.par_chunks_mut(oh * ow)
            .enumerate()
            .for_each(|(bc, dst)| {
                let plane = &x[bc * h * w..(bc + 1) * h * w];
                for (d, i) in dst.iter_mut().zip(self.argmax_plane(plane, h, w)) {
                    *d = plane[i];
                }
            });
        Ok((CpuStorage::F32(out), Shape::from((b, c, oh, ow))))
    }

    fn bwd(
        &self,
        arg: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let (b, c, h, w) = arg.dims4()?;
        let (oh, ow) = (self.out_len(h), self.out_len(w));
        let x: Vec<f32> = arg.flatten_all()?.to_vec1()?;
        let g: Vec<f32> = grad_res.flatten_all()?.to_vec1()?;
        let mut dx = vec![0f32; x.len()];
        for bc in 0..b * c {
            let plane = &x[bc * h * w..(bc + 1) * h * w];
            let grads = &g[bc * oh * ow..(bc + 1) * oh * ow];
            let dst = &mut dx[bc * h * w..(bc + 1) * h * w];
            for (gv, i) in grads.iter().zip(self.argmax_plane(plane, h, w)) {
                dst[i] += gv;
            }
        }
        Ok(Some(Tensor::from_vec(dx, (b, c, h, w), arg.device())?))
    }
}

#[cfg(test)]
mod tests {
    use super::MaxPool2d;
    use candle_core::{Device, Tensor, Var};

    #[test]
    fn pools_with_padding_and_routes_gradients_to_the_maxima() {
        // 1x1x4x4, values 0..16: 3x3/2 pooling with padding 1 gives a 2x2 output whose maxima
        // are at input (1,1), (1,3), (3,1), (3,3).
        let x = Var::from_tensor(
            &Tensor::arange(0f32, 16.0, &Device::Cpu)
                .unwrap()
                .reshape((1, 1, 4, 4))
                .unwrap(),
        )
        .unwrap();
        let pool = MaxPool2d {
            kernel: 3,
            stride: 2,
            padding: 1,
        };
        let y = pool.forward(x.as_tensor()).unwrap();
        assert_eq!(
            y.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            vec![5.0, 7.0, 13.0, 15.0]
        );
        let grads = (y * Tensor::new(&[[[[1f32, 2.0], [3.0, 4.0]]]], &Device::Cpu).unwrap())
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let g: Vec<f32> = grads
            .get(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let mut want = vec![0f32; 16];
        (want[5], want[7], want[13], want[15]) = (1.0, 2.0, 3.0, 4.0);
        assert_eq!(g, want);
    }
}
