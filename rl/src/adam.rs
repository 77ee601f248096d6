//! Adam over a flat parameter slice, as `torch.optim.Adam` computes it.
//!
//! Where it sits: [`crate::ppo`] calls [`Adam::step`] once per minibatch with the clipped
//! gradient of the whole actor-critic vector. Per element, at step `t`:
//!
//! ```text
//! m <- b1 m + (1 - b1) g
//! v <- b2 v + (1 - b2) g^2
//! p <- p - (lr / (1 - b1^t)) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)
//! ```
//!
//! which is the bias-corrected update with `eps` added after the correction, exactly
//! PyTorch's order. PPO uses `eps = 1e-5` (CleanRL, SB3) rather than PyTorch's 1e-8.

/// Adam state: first and second moments and the step count.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    /// Exponential decay of the first moment.
    pub beta1: f32,
    /// Exponential decay of the second moment.
    pub beta2: f32,
    /// Added to the denominator.
    pub eps: f32,
    m: Vec<f32>,
    v: Vec<f32>,
    t: u64,
}

impl Adam {
    /// Fresh state (zero moments) for `n` parameters.
    pub fn new(n: usize, beta1: f32, beta2: f32, eps: f32) -> Self {
        Self {
            beta1,
            beta2,
            eps,
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
        }
    }

    /// Forgets the moments and the step count.
    pub fn reset(&mut self) {
        self.m.fill(0.0);
        self.v.fill(0.0);
        self.t = 0;
    }

    /// Steps taken since the last reset.
    pub fn steps(&self) -> u64 {
        self.t
    }

    /// One update of `params` with gradient `grads` and learning rate `lr`.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32], lr: f32) {
        assert_eq!(params.len(), self.m.len(), "adam: parameter count");
        assert_eq!(grads.len(), self.m.len(), "adam: gradient count");
        self.t += 1;
        let t = i32::try_from(self.t).unwrap_or(i32::MAX);
        let bc1 = 1.0 - self.beta1.powi(t);
        let bc2_sqrt = (1.0 - self.beta2.powi(t)).sqrt();
        let step = lr / bc1;
        crate::simd::adam(
            params,
            grads,
            &mut self.m,
            &mut self.v,
            self.beta1,
            self.beta2,
            step,
            bc2_sqrt,
            self.eps,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_each_parameter_by_about_lr_against_the_gradient_sign() {
        // After one step m_hat = g and v_hat = g^2, so the step is lr * g / (|g| + eps).
        let mut adam = Adam::new(3, 0.9, 0.999, 1e-5);
        let mut p = vec![1.0, 1.0, 1.0];
        adam.step(&mut p, &[0.5, -2.0, 0.0], 0.1);
        assert!((p[0] - (1.0 - 0.1 * 0.5 / (0.5 + 1e-5))).abs() < 1e-6);
        assert!((p[1] - (1.0 + 0.1 * 2.0 / (2.0 + 1e-5))).abs() < 1e-6);
        assert_eq!(p[2], 1.0);
    }

    #[test]
    fn minimises_a_quadratic() {
        let mut adam = Adam::new(2, 0.9, 0.999, 1e-5);
        let mut p = vec![3.0_f32, -2.0];
        for _ in 0..2000 {
            let g = [2.0 * (p[0] - 1.0), 2.0 * (p[1] + 0.5)];
            adam.step(&mut p, &g, 0.01);
        }
        assert!(
            (p[0] - 1.0).abs() < 1e-2 && (p[1] + 0.5).abs() < 1e-2,
            "{p:?}"
        );
        assert_eq!(adam.steps(), 2000);
    }
}
