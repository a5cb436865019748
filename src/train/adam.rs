//! [`Adam`]: candle's AdamW update (`candle_nn::AdamW`, the same formula and moments), done in
//! one pass per variable on the CPU instead of a dozen tensor operations, each with its own
//! output buffer, the variables side by side on candle's threads; on other devices it is
//! candle's AdamW.

use candle_core::backprop::GradStore;
use candle_core::{Device, Tensor, Var};
use candle_nn::{Optimizer, ParamsAdamW};

/// One variable and its moments.
struct CpuVar {
    var: Var,
    m: Vec<f32>,
    v: Vec<f32>,
}

/// AdamW with decoupled weight decay, as `candle_nn::AdamW`.
pub struct Adam(Inner);

enum Inner {
    /// The fused update over f32 CPU variables.
    Cpu {
        /// Variables and moments.
        vars: Vec<CpuVar>,
        /// Hyper-parameters.
        params: ParamsAdamW,
        /// Steps taken.
        step_t: i32,
    },
    /// candle's AdamW (GPU variables, other dtypes).
    Candle(candle_nn::AdamW),
}

impl Adam {
    /// The update for `vars` (every non-float variable is skipped, as candle's AdamW does).
    pub fn new(vars: Vec<Var>, params: ParamsAdamW) -> candle_core::Result<Self> {
        let vars: Vec<Var> = vars.into_iter().filter(|v| v.dtype().is_float()).collect();
        let cpu_f32 = vars
            .iter()
            .all(|v| matches!(v.device(), Device::Cpu) && v.dtype() == candle_core::DType::F32);
        if !cpu_f32 {
            return Ok(Self(Inner::Candle(candle_nn::AdamW::new(vars, params)?)));
        }
        let vars = vars
            .into_iter()
            .map(|var| {
                let n = var.elem_count();
                CpuVar {
                    var,
                    m: vec![0.0; n],
                    v: vec![0.0; n],
                }
            })
            .collect();
        Ok(Self(Inner::Cpu {
            vars,
            params,
            step_t: 0,
        }))
    }

    /// Whether the update is the fused CPU one.
    pub fn is_fused(&self) -> bool {
        matches!(self.0, Inner::Cpu { .. })
    }

    /// Sets the learning rate.
    pub fn set_learning_rate(&mut self, lr: f64) {
        match &mut self.0 {
            Inner::Cpu { params, .. } => params.lr = lr,
            Inner::Candle(opt) => opt.set_learning_rate(lr),
        }
    }

    /// One update from `grads`; variables without a gradient keep their values and moments.
    pub fn step(&mut self, grads: &GradStore) -> candle_core::Result<()> {
        let (vars, params, step_t) = match &mut self.0 {
            Inner::Cpu {
                vars,
                params,
                step_t,
            } => (vars, params, step_t),
            Inner::Candle(opt) => return opt.step(grads),
        };
        *step_t += 1;
        let (b1, b2) = (params.beta1, params.beta2);
        let scale_m = (1.0 / (1.0 - b1.powi(*step_t))) as f32;
        let scale_v = (1.0 / (1.0 - b2.powi(*step_t))) as f32;
        let decay = (1.0 - params.lr * params.weight_decay) as f32;
        let (lr, eps) = (params.lr as f32, params.eps as f32);
        let (b1, b2) = (b1 as f32, b2 as f32);
        // The variables side by side on candle's threads: each one's update is the same
        // whichever thread runs it.
        let first_error = std::sync::Mutex::new(None);
        crate::threads::on_candle_threads(vars.iter_mut().collect(), |cv: &mut CpuVar| {
            let Some(g) = grads.get(cv.var.as_tensor()) else {
                return;
            };
            let mut update = || -> candle_core::Result<()> {
                let g = g.flatten_all()?.to_vec1::<f32>()?;
                let mut theta = cv.var.as_tensor().flatten_all()?.to_vec1::<f32>()?;
                for (((t, m), v), g) in theta.iter_mut().zip(&mut cv.m).zip(&mut cv.v).zip(&g) {
                    *m = *m * b1 + g * (1.0 - b1);
                    *v = *v * b2 + g * g * (1.0 - b2);
                    let (m_hat, v_hat) = (*m * scale_m, *v * scale_v);
                    *t = *t * decay - m_hat / (v_hat.sqrt() + eps) * lr;
                }
                let shape = cv.var.shape().clone();
                cv.var
                    .set(&Tensor::from_vec(theta, shape, cv.var.device())?)
            };
            if let Err(e) = update() {
                first_error
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .get_or_insert(e);
            }
        });
        match first_error
            .into_inner()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
        {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// Backward pass of `loss` and one update.
    pub fn backward_step(&mut self, loss: &Tensor) -> candle_core::Result<()> {
        let grads = loss.backward()?;
        self.step(&grads)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_candles_adamw_over_several_steps() {
        let d = Device::Cpu;
        let init = Tensor::randn(0f32, 1.0, (3, 5), &d).unwrap();
        let (a, b) = (
            Var::from_tensor(&init).unwrap(),
            Var::from_tensor(&init).unwrap(),
        );
        let params = ParamsAdamW {
            lr: 1e-2,
            weight_decay: 0.01,
            ..Default::default()
        };
        let mut ours = Adam::new(vec![a.clone()], params.clone()).unwrap();
        assert!(ours.is_fused());
        let mut theirs = candle_nn::AdamW::new(vec![b.clone()], params).unwrap();
        let target = Tensor::randn(0f32, 1.0, (3, 5), &d).unwrap();
        let loss = |v: &Var| {
            (v.as_tensor() - &target)
                .unwrap()
                .sqr()
                .unwrap()
                .sum_all()
                .unwrap()
        };
        for _ in 0..5 {
            ours.backward_step(&loss(&a)).unwrap();
            theirs.backward_step(&loss(&b)).unwrap();
        }
        let diff = crate::model::max_abs_diff(a.as_tensor(), b.as_tensor()).unwrap();
        assert!(diff < 1e-6, "{diff}");
        assert!(crate::model::max_abs_diff(a.as_tensor(), &init).unwrap() > 1e-2);
    }
}
