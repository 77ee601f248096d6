//! The worker's model between blocks: the tip's global params plus the worker's own
//! progress that the chain does not hold yet. This is what lets the worker train the next
//! round while a block is mined, relayed and validated, instead of idling (DESIGN.md §5).
//!
//! The bookkeeping, per base tip `B` with global params `P_B`:
//! * `params` (θ) is what the next round trains from; rounds replace it with their result.
//! * `reference` is what the chain will hold of θ's history once our update on `B` is
//!   applied: `P_B` before we send, `P_B - g` after sending `g`.
//! * On a new tip `B'`, the progress the chain does not hold (`θ - reference`) is carried
//!   over: `θ <- P_B' + (θ - reference)`, `reference <- P_B'`. The next update on `B'` is
//!   then exactly that unsent progress.
//!
//! * While the next block is mined, the candidate `C` the node's pool would make (its own
//!   update among those of the peers that have arrived) can stand in for it
//!   ([`LocalModel::speculate`]): `θ <- C + (θ - reference)`, `reference <- C`, the base
//!   unchanged. The rebase on the block that arrives then corrects θ by only `P_B' - C`.
//!
//! A lone node (its own update is the block's aggregate, `P_B' = P_B - g`) thus trains as
//! plain PPO: every rebase is the identity. With peers, rounds trained while the block was
//! on its way are applied on top of the newer model (one block stale: the staleness
//! window allows it). When blocks come no slower than rounds, the worker sends one update
//! per round from the tip's params, as the paper's Algorithm 1.

use swarm_chain::hash::BlockHash;
use swarm_chain::validate::l2_norm;

/// Rounds a worker trains past its last sent update before it waits for a new tip: bounds
/// how far its local model drifts from the global one when blocks stall.
pub const MAX_ROUNDS_AHEAD: u32 = 16;

/// See the module docs.
#[derive(Debug, Clone)]
pub struct LocalModel {
    base: BlockHash,
    base_params: Vec<f32>,
    params: Vec<f32>,
    reference: Vec<f32>,
    sent_on_base: bool,
    rounds_since_sent: u32,
    rounds_ahead: u32,
}

impl LocalModel {
    /// Starts at a tip's global params, with nothing trained.
    #[must_use]
    pub fn new(base: BlockHash, global: &[f32]) -> Self {
        Self {
            base,
            base_params: global.to_vec(),
            params: global.to_vec(),
            reference: global.to_vec(),
            sent_on_base: false,
            rounds_since_sent: 0,
            rounds_ahead: MAX_ROUNDS_AHEAD,
        }
    }

    /// How many rounds the worker may train past its last sent update before it waits
    /// for a new tip ([`MAX_ROUNDS_AHEAD`] unless set). 0 makes it a lockstep worker:
    /// after an update, its next round starts from the next tip's params.
    #[must_use]
    pub fn with_rounds_ahead(mut self, rounds: u32) -> Self {
        self.rounds_ahead = rounds;
        self
    }

    /// The tip the next update is expressed against.
    #[must_use]
    pub fn base(&self) -> BlockHash {
        self.base
    }

    /// What the next round trains from.
    #[must_use]
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// A round finished: its trained params replace θ.
    pub fn trained(&mut self, params: Vec<f32>) {
        debug_assert_eq!(params.len(), self.params.len());
        self.params = params;
        self.rounds_since_sent = self.rounds_since_sent.saturating_add(1);
    }

    /// The best tip moved to `base` with global params `global`: carry the unsent progress
    /// over onto it.
    pub fn rebase(&mut self, base: BlockHash, global: &[f32]) {
        if base == self.base {
            return;
        }
        self.carry_onto(global);
        global.clone_into(&mut self.base_params);
        self.base = base;
        self.sent_on_base = false;
    }

    /// A block on [`Self::base`] is being mined and `candidate` is the model it would
    /// make (a template of the updates this node has seen on the base, its own among
    /// them): carry the unsent progress onto it, as onto a tip, so the next rounds train
    /// from where the swarm is about to be rather than from the base plus our own update
    /// alone. The base stays: updates are still expressed against the chain's tip, and
    /// the [`Self::rebase`] on the block that arrives moves θ by only what the block and
    /// the candidate differ by. A no-op until an update was sent on the base (the
    /// candidate holds it; before that the progress is measured against the base's params).
    pub fn speculate(&mut self, candidate: &[f32]) {
        if !self.sent_on_base || candidate.len() != self.params.len() {
            return;
        }
        self.carry_onto(candidate);
    }

    /// `θ <- model + (θ - reference)`, `reference <- model`: the progress the chain does
    /// not hold yet, moved onto `model`.
    fn carry_onto(&mut self, model: &[f32]) {
        for ((theta, &r), &m) in self.params.iter_mut().zip(&self.reference).zip(model) {
            *theta = m + (*theta - r);
        }
        model.clone_into(&mut self.reference);
    }

    /// Whether the worker has trained as many rounds as it may
    /// ([`Self::with_rounds_ahead`]) since an update sent on [`Self::base`], and should
    /// wait for a new tip before it trains again.
    #[must_use]
    pub fn should_wait(&self) -> bool {
        self.sent_on_base && self.rounds_since_sent >= self.rounds_ahead
    }

    /// The update to send on [`Self::base`], if none has been sent on it yet and a round
    /// was trained since the last one: `P_B - θ`, scaled down to just under `max_norm`
    /// if longer (what does not fit is carried to the next update). Call
    /// [`Self::sent`] once the update is on its way.
    #[must_use]
    pub fn pending_update(&self, max_norm: f64) -> Option<Vec<f32>> {
        if self.sent_on_base || self.rounds_since_sent == 0 {
            return None;
        }
        let mut g: Vec<f32> = self
            .base_params
            .iter()
            .zip(&self.params)
            .map(|(b, t)| b - t)
            .collect();
        if l2_norm(&g) > max_norm {
            scale_to_norm(&mut g, max_norm);
        }
        Some(g)
    }

    /// `update` (from [`Self::pending_update`]) was admitted and published on the base.
    pub fn sent(&mut self, update: &[f32]) {
        let whole = update
            .iter()
            .zip(&self.base_params)
            .zip(&self.params)
            .all(|((g, b), t)| g.to_bits() == (b - t).to_bits());
        if whole {
            // Exactly θ, so that with nothing trained since, the rebase lands on the new
            // global params bit for bit (`b - (b - x)` need not be `x` in floating point,
            // and a lone node must train from the chain's model).
            self.reference.clone_from(&self.params);
        } else {
            for ((r, &b), &g) in self.reference.iter_mut().zip(&self.base_params).zip(update) {
                *r = b - g;
            }
        }
        self.sent_on_base = true;
        self.rounds_since_sent = 0;
    }
}

/// Scales `v` so that its norm (as the chain's rule computes it) is just under `norm`
/// (0.1 % under, against rounding); a zero or non-finite vector is left as it is.
pub fn scale_to_norm(v: &mut [f32], norm: f64) {
    let now = l2_norm(v);
    if now > 0.0 && now.is_finite() {
        #[allow(clippy::cast_possible_truncation)] // a ratio, exact enough in f32
        let s = (norm * 0.999 / now) as f32;
        for x in v {
            *x *= s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hash(b: u8) -> BlockHash {
        BlockHash::from_bytes([b; 32])
    }

    /// `P_B - (sum of updates) / sqrt(m)`, the devnet's `sqrt_scaled_mean` with `sgd(1)`.
    fn block(p: &[f32], updates: &[&[f32]]) -> Vec<f32> {
        let s = (updates.len() as f32).sqrt();
        p.iter()
            .enumerate()
            .map(|(i, &x)| x - updates.iter().map(|u| u[i]).sum::<f32>() / s)
            .collect()
    }

    #[test]
    fn a_lone_node_trains_as_plain_ppo_across_blocks() {
        let p0 = vec![1.0f32, 2.0, 3.0];
        let mut m = LocalModel::new(hash(0), &p0);
        assert_eq!(m.pending_update(100.0), None, "nothing trained yet");
        m.trained(vec![0.5, 2.5, 3.0]);
        let g = m.pending_update(100.0).unwrap();
        assert_eq!(g, vec![0.5, -0.5, 0.0]);
        m.sent(&g);
        assert_eq!(m.pending_update(100.0), None, "one update per base");
        // Two more rounds while the block is mined.
        m.trained(vec![0.25, 2.5, 3.5]);
        m.trained(vec![0.0, 3.0, 3.5]);
        let p1 = block(&p0, &[&g]);
        m.rebase(hash(1), &p1);
        assert_eq!(m.params(), &[0.0, 3.0, 3.5], "the rebase is the identity");
        let g1 = m.pending_update(100.0).unwrap();
        assert_eq!(g1, vec![0.5, -0.5, -0.5], "the rounds the chain lacks");
        m.sent(&g1);
        m.rebase(hash(2), &block(&p1, &[&g1]));
        assert_eq!(m.params(), &[0.0, 3.0, 3.5]);
        assert_eq!(
            m.pending_update(100.0),
            None,
            "no round since the last update"
        );
    }

    #[test]
    fn progress_is_carried_onto_a_block_of_many_updates() {
        let p0 = vec![0.0f32; 2];
        let mut m = LocalModel::new(hash(0), &p0);
        m.trained(vec![-1.0, 0.0]);
        let g = m.pending_update(100.0).unwrap();
        m.sent(&g);
        m.trained(vec![-1.0, -2.0]); // progress (0, -2) after sending
        let other = [1.0f32, 0.0];
        let p1 = block(&p0, &[&g, &other, &other, &other]); // sum (4, 0) over sqrt(4)
        assert_eq!(p1, vec![-2.0, 0.0]);
        m.rebase(hash(1), &p1);
        assert_eq!(
            m.params(),
            &[-2.0, -2.0],
            "the peers' step plus our unsent progress"
        );
        assert_eq!(m.pending_update(100.0).unwrap(), vec![0.0, 2.0]);
    }

    #[test]
    fn an_update_not_sent_stays_in_the_next_one() {
        let p0 = vec![0.0f32; 2];
        let mut m = LocalModel::new(hash(0), &p0);
        m.trained(vec![1.0, 1.0]);
        // Not admitted (say the pool was full): `sent` is not called.
        let p1 = vec![10.0f32, 10.0];
        m.rebase(hash(1), &p1);
        assert_eq!(m.params(), &[11.0, 11.0]);
        assert_eq!(m.pending_update(100.0).unwrap(), vec![-1.0, -1.0]);
    }

    #[test]
    fn long_updates_are_clipped_and_the_rest_carried() {
        let p0 = vec![0.0f32; 2];
        let mut m = LocalModel::new(hash(0), &p0);
        m.trained(vec![-30.0, -40.0]); // norm 50
        let g = m.pending_update(10.0).unwrap();
        let n = l2_norm(&g);
        assert!(n < 10.0 && n > 9.98, "{n}");
        m.sent(&g);
        // The block applies g alone; the remaining 40 of length carry over.
        let p1 = block(&p0, &[&g]);
        m.rebase(hash(1), &p1);
        let rest = m.pending_update(100.0);
        assert_eq!(rest, None, "no round since; the carried part waits for one");
        m.trained(m.params().to_vec());
        let rest = m.pending_update(100.0).unwrap();
        assert!((l2_norm(&rest) - 40.0).abs() < 0.1, "{rest:?}");
    }

    #[test]
    fn a_candidate_block_moves_the_next_rounds_and_the_real_block_only_corrects() {
        let p0 = vec![0.0f32; 2];
        let mut m = LocalModel::new(hash(0), &p0);
        m.trained(vec![-1.0, 0.0]);
        m.speculate(&[5.0, 5.0]);
        assert_eq!(
            m.params(),
            &[-1.0, 0.0],
            "nothing sent on the base: no candidate"
        );
        let g = m.pending_update(100.0).unwrap();
        m.sent(&g);
        let other = [1.0f32, 0.0];
        let p1 = block(&p0, &[&g, &other, &other, &other]);
        m.speculate(&p1);
        assert_eq!(m.params(), p1.as_slice(), "trains from the block to come");
        assert_eq!(m.pending_update(100.0), None, "still one update per base");
        m.trained(vec![-2.0, -2.0]); // progress (0, -2) from the candidate
        // The block that arrives holds one update more than the candidate did.
        let p1_real = block(&p0, &[&g, &other, &other, &other, &other]);
        m.rebase(hash(1), &p1_real);
        let expected: Vec<f32> = p1_real
            .iter()
            .zip([0.0, -2.0])
            .map(|(p, d)| p + d)
            .collect();
        assert_eq!(m.params(), expected.as_slice());
        assert_eq!(
            m.pending_update(100.0).unwrap(),
            vec![0.0, 2.0],
            "only our progress"
        );
    }

    #[test]
    fn a_candidate_equal_to_the_block_is_bit_identical_to_waiting_for_it() {
        let p0 = vec![0.3f32, -0.7, 1.1];
        let mut m = LocalModel::new(hash(0), &p0);
        m.trained(vec![0.1, -0.2, 0.9]);
        let g = m.pending_update(100.0).unwrap();
        m.sent(&g);
        let p1 = block(&p0, &[&g, &[0.01, 0.02, -0.03]]);
        let mut waited = m.clone();
        m.speculate(&p1);
        m.rebase(hash(1), &p1);
        waited.rebase(hash(1), &p1);
        assert_eq!(m.params(), waited.params());
        assert_eq!(m.params(), p1.as_slice());
    }

    #[test]
    fn waits_only_after_many_rounds_past_a_sent_update() {
        let mut m = LocalModel::new(hash(0), &[0.0]);
        for _ in 0..MAX_ROUNDS_AHEAD {
            m.trained(vec![1.0]);
            assert!(!m.should_wait(), "nothing sent: the next round sends");
        }
        let g = m.pending_update(100.0).unwrap();
        m.sent(&g);
        for _ in 1..MAX_ROUNDS_AHEAD {
            m.trained(vec![1.0]);
        }
        assert!(!m.should_wait());
        m.trained(vec![1.0]);
        assert!(m.should_wait());
        m.rebase(hash(1), &[1.0]);
        assert!(!m.should_wait());
    }

    #[test]
    fn a_lockstep_worker_waits_right_after_each_update() {
        let mut m = LocalModel::new(hash(0), &[0.0]).with_rounds_ahead(0);
        assert!(!m.should_wait(), "nothing sent on the base yet");
        m.trained(vec![1.0]);
        assert!(!m.should_wait());
        let g = m.pending_update(100.0).unwrap();
        m.sent(&g);
        assert!(m.should_wait(), "the next round must start from a new tip");
        m.rebase(hash(1), &[-1.0]);
        assert!(!m.should_wait());
        assert_eq!(m.params(), &[-1.0], "and from that tip's params");
    }
}
