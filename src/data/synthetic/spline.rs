//! Natural cubic splines on uniform knots: C2-continuous, so the IMU simulated from their
//! derivatives is smooth.

/// A natural cubic spline through `values` at times `t0 + k * dt`.
#[derive(Debug, Clone)]
pub struct CubicSpline {
    t0: f64,
    dt: f64,
    values: Vec<f64>,
    /// Second derivatives at the knots.
    m: Vec<f64>,
}

impl CubicSpline {
    /// Fits the spline (Thomas algorithm on the tridiagonal system). Needs at least 2 values.
    pub fn new(t0: f64, dt: f64, values: Vec<f64>) -> Self {
        let n = values.len();
        let mut m = vec![0.0; n];
        if n > 2 {
            // (m_{i-1} + 4 m_i + m_{i+1}) = 6 (y_{i+1} - 2 y_i + y_{i-1}) / dt^2, m_0 = m_{n-1} = 0.
            let k = n - 2;
            let mut c = vec![0.0; k];
            let mut d = vec![0.0; k];
            for i in 0..k {
                let rhs = 6.0 * (values[i + 2] - 2.0 * values[i + 1] + values[i]) / (dt * dt);
                let (a, b) = (1.0, 4.0);
                if i == 0 {
                    c[i] = 1.0 / b;
                    d[i] = rhs / b;
                } else {
                    let denom = b - a * c[i - 1];
                    c[i] = 1.0 / denom;
                    d[i] = (rhs - a * d[i - 1]) / denom;
                }
            }
            for i in (0..k).rev() {
                let next = if i + 1 < k { m[i + 2] } else { 0.0 };
                m[i + 1] = d[i] - c[i] * next;
            }
        }
        Self { t0, dt, values, m }
    }

    fn segment(&self, t: f64) -> (usize, f64) {
        let n = self.values.len();
        let u = ((t - self.t0) / self.dt).clamp(0.0, (n - 1) as f64);
        let i = (u.floor() as usize).min(n.saturating_sub(2));
        (i, (u - i as f64) * self.dt)
    }

    /// Value at `t` (clamped to the knot range).
    pub fn eval(&self, t: f64) -> f64 {
        if self.values.len() == 1 {
            return self.values[0];
        }
        let (i, x) = self.segment(t);
        let h = self.dt;
        let (y0, y1, m0, m1) = (self.values[i], self.values[i + 1], self.m[i], self.m[i + 1]);
        let a = (m1 - m0) / (6.0 * h);
        let b = m0 / 2.0;
        let c = (y1 - y0) / h - h * (2.0 * m0 + m1) / 6.0;
        y0 + x * (c + x * (b + x * a))
    }

    /// First derivative at `t`.
    pub fn derivative(&self, t: f64) -> f64 {
        if self.values.len() == 1 {
            return 0.0;
        }
        let (i, x) = self.segment(t);
        let h = self.dt;
        let (y0, y1, m0, m1) = (self.values[i], self.values[i + 1], self.m[i], self.m[i + 1]);
        let a = (m1 - m0) / (6.0 * h);
        let b = m0 / 2.0;
        let c = (y1 - y0) / h - h * (2.0 * m0 + m1) / 6.0;
        c + x * (2.0 * b + 3.0 * a * x)
    }

    /// Last knot time.
    pub fn t_end(&self) -> f64 {
        self.t0 + self.dt * (self.values.len().saturating_sub(1)) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_knots_and_reproduces_lines() {
        let s = CubicSpline::new(0.0, 0.5, vec![0.0, 1.0, 2.0, 3.0, 4.0]);
        for k in 0..5 {
            assert!((s.eval(k as f64 * 0.5) - k as f64).abs() < 1e-12);
        }
        assert!((s.eval(0.8) - 1.6).abs() < 1e-12);
        assert!((s.derivative(1.3) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn smooth_through_curved_data() {
        let ys: Vec<f64> = (0..50).map(|k| (k as f64 * 0.1).sin()).collect();
        let s = CubicSpline::new(0.0, 0.1, ys);
        assert!((s.eval(2.05) - 2.05f64.sin()).abs() < 1e-4);
        assert!((s.derivative(2.05) - 2.05f64.cos()).abs() < 1e-3);
    }
}
