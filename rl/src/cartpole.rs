//! Gymnasium's CartPole-v1, ported exactly: the correctness check for PPO.
//!
//! Where it sits: an [`Env`] like the arm; `tests/cartpole.rs` trains PPO on it with the
//! rl-baselines3-zoo hyperparameters and asserts the return.
//!
//! Same constants, same semi-implicit-free Euler integration (`x += tau * x_dot` before
//! `x_dot += tau * x_acc`), same thresholds (|x| > 2.4, |theta| > 12 degrees), reward 1
//! on every step including the terminating one, truncation after 500 steps (the
//! `TimeLimit` wrapper of `CartPole-v1`), and reset to a state drawn uniformly from
//! `[-0.05, 0.05)^4`. The physics runs in `f64` as NumPy does; observations are `f32`.
//! The reset draws come from ChaCha8 seeded with the episode seed, not NumPy's PCG64,
//! so episodes match Gymnasium's distribution, not its exact seeds.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::env::{ActionRef, ActionSpace, Env, EnvSpec, Transition};

const GRAVITY: f64 = 9.8;
const MASS_CART: f64 = 1.0;
const MASS_POLE: f64 = 0.1;
const TOTAL_MASS: f64 = MASS_POLE + MASS_CART;
/// Half the pole's length.
const LENGTH: f64 = 0.5;
const POLE_MASS_LENGTH: f64 = MASS_POLE * LENGTH;
const FORCE_MAG: f64 = 10.0;
/// Seconds between state updates.
const TAU: f64 = 0.02;
/// 12 degrees, as Gymnasium computes it.
const THETA_THRESHOLD: f64 = 12.0 * 2.0 * std::f64::consts::PI / 360.0;
const X_THRESHOLD: f64 = 2.4;
/// `gym.make("CartPole-v1")` wraps the env in `TimeLimit(max_episode_steps=500)`.
pub const MAX_EPISODE_STEPS: u32 = 500;

/// The cart-pole state `[x, x_dot, theta, theta_dot]` and the step counter.
#[derive(Debug, Clone, Default)]
pub struct CartPole {
    state: [f64; 4],
    steps: u32,
}

impl CartPole {
    /// A cart-pole; call [`Env::reset`] before stepping.
    pub fn new() -> Self {
        Self::default()
    }

    /// The physical state `[x, x_dot, theta, theta_dot]`.
    pub fn state(&self) -> [f64; 4] {
        self.state
    }

    /// Sets the physical state (tests and hand-made scenarios).
    pub fn set_state(&mut self, state: [f64; 4]) {
        self.state = state;
    }

    fn write_obs(&self, obs: &mut [f32]) {
        for (o, &s) in obs.iter_mut().zip(&self.state) {
            #[allow(clippy::cast_possible_truncation)] // Gymnasium returns float32 too
            let v = s as f32;
            *o = v;
        }
    }
}

impl Env for CartPole {
    fn spec(&self) -> EnvSpec {
        EnvSpec {
            obs_dim: 4,
            action: ActionSpace::Discrete(vec![2]),
        }
    }

    fn reset(&mut self, seed: u64, obs: &mut [f32]) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for s in &mut self.state {
            *s = rng.random_range(-0.05..0.05);
        }
        self.steps = 0;
        self.write_obs(obs);
    }

    fn step(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Transition {
        let push_right = matches!(action, ActionRef::Discrete(a) if a.first() == Some(&1));
        let [x, x_dot, theta, theta_dot] = self.state;
        let force = if push_right { FORCE_MAG } else { -FORCE_MAG };
        let (sintheta, costheta) = theta.sin_cos();
        let temp = (force + POLE_MASS_LENGTH * theta_dot * theta_dot * sintheta) / TOTAL_MASS;
        let theta_acc = (GRAVITY * sintheta - costheta * temp)
            / (LENGTH * (4.0 / 3.0 - MASS_POLE * costheta * costheta / TOTAL_MASS));
        let x_acc = temp - POLE_MASS_LENGTH * theta_acc * costheta / TOTAL_MASS;
        self.state = [
            x + TAU * x_dot,
            x_dot + TAU * x_acc,
            theta + TAU * theta_dot,
            theta_dot + TAU * theta_acc,
        ];
        self.steps += 1;
        let [x, _, theta, _] = self.state;
        let terminated = !(-X_THRESHOLD..=X_THRESHOLD).contains(&x)
            || !(-THETA_THRESHOLD..=THETA_THRESHOLD).contains(&theta);
        self.write_obs(obs);
        Transition {
            reward: 1.0,
            terminated,
            truncated: !terminated && self.steps >= MAX_EPISODE_STEPS,
            success: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reset_is_seeded_and_within_005() {
        let (mut a, mut b) = (CartPole::new(), CartPole::new());
        let (mut oa, mut ob) = ([0.0; 4], [0.0; 4]);
        a.reset(42, &mut oa);
        b.reset(42, &mut ob);
        assert_eq!(oa, ob);
        assert!(oa.iter().all(|v| v.abs() < 0.05));
        b.reset(43, &mut ob);
        assert_ne!(oa, ob);
    }

    #[test]
    fn one_step_matches_hand_computed_euler_update() {
        let mut env = CartPole::new();
        env.set_state([0.0, 0.0, 0.0, 0.0]);
        let mut obs = [0.0; 4];
        let t = env.step(ActionRef::Discrete(&[1]), &mut obs);
        // theta = 0: temp = 10/1.1, theta_acc = -temp / (0.5 * (4/3 - 0.1/1.1)),
        // x_acc = temp - 0.05 * theta_acc / 1.1; positions move only on the next step.
        let temp = 10.0 / 1.1;
        let theta_acc = -temp / (0.5 * (4.0 / 3.0 - 0.1 / 1.1));
        let x_acc = temp - 0.05 * theta_acc / 1.1;
        let s = env.state();
        assert_eq!(s[0], 0.0);
        assert!((s[1] - 0.02 * x_acc).abs() < 1e-12);
        assert_eq!(s[2], 0.0);
        assert!((s[3] - 0.02 * theta_acc).abs() < 1e-12);
        assert_eq!(
            t,
            Transition {
                reward: 1.0,
                terminated: false,
                truncated: false,
                success: false
            }
        );
    }

    #[test]
    fn terminates_past_the_thresholds_and_truncates_at_500() {
        let mut env = CartPole::new();
        let mut obs = [0.0; 4];
        env.set_state([2.399, 1.0, 0.0, 0.0]);
        assert!(env.step(ActionRef::Discrete(&[1]), &mut obs).terminated);
        env.set_state([0.0, 0.0, 0.2094, 0.1]);
        let t = env.step(ActionRef::Discrete(&[0]), &mut obs);
        assert!(t.terminated && t.reward == 1.0);
        // Balancing by hand (push toward the lean) never fails: truncation at step 500.
        env.reset(0, &mut obs);
        let mut last = Transition::default();
        for step in 1..=MAX_EPISODE_STEPS {
            let a = u32::from(obs[2] + 0.1 * obs[3] > 0.0);
            last = env.step(ActionRef::Discrete(&[a]), &mut obs);
            assert!(!last.terminated, "fell at step {step}");
            assert_eq!(last.truncated, step == MAX_EPISODE_STEPS);
        }
        assert!(last.truncated);
    }
}
