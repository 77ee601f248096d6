//! One simulated network: N PPO workers, optional Byzantine workers, and the chain's own
//! block template, one round at a time.
//!
//! A round, exactly as DESIGN.md §2 and the node's worker and miner run it, minus the
//! wires and the proof of work:
//!
//! 1. every honest worker rebases its local model on the tip (`swarm_worker::local_model`,
//!    the node's own) and runs `Worker::run_round` from it (at most `threads` at a time,
//!    std scoped threads);
//! 2. each worker's progress since its last update is signed as an `UpdateMsg` on the tip
//!    by a fresh ed25519 key (a new pseudonym every round); Byzantine workers sign their
//!    crafted vectors the same way; then every worker trains `rounds_per_block - 1` more
//!    rounds while "the block is mined" (the node's pipelining; with 1, each worker trains
//!    exactly one round per block from the tip's params, the paper's Algorithm 1);
//! 3. a `late_fraction` of the honest messages miss this block and reach the next one
//!    (their base is then the grandparent, as ~14 % of updates on the devnet are);
//! 4. `swarm_chain::build_template` checks every candidate with the validators' rules
//!    (signature, norm, staleness window, no replay, size), aggregates them with the
//!    genesis rule and applies the genesis server optimizer: the new tip state, bit for bit
//!    what every validator recomputes (rule 7);
//! 5. the block joins the [`Ledger`] and its state is the next round's global model.
//!
//! [`Pipeline`] says what a worker does while the block is mined: `TrainAhead` is the
//! node's worker (step 2 signs the rounds trained during the last block as soon as its
//! tip is known, and the training runs after it, from the worker's own model).
//!
//! Training runs on worker threads (which set flush-to-zero inside `run_round`); signing
//! and the template run on the caller's thread, which never sets it (DESIGN.md §3).

use std::collections::HashSet;
use std::time::Instant;

use ed25519_dalek::SigningKey;
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::{ChaCha8Rng, ChaCha20Rng};
use swarm_chain::update::{Pseudonym, UpdateMsg, UpdateParts, UpdateStats};
use swarm_chain::validate::ChainView;
use swarm_chain::{BlockHash, ChainError, ChainId, MsgId, SealedHeader, Template, build_template};
use swarm_rl::arm::{ArmConfig, ArmEnv};
use swarm_rl::policy::Policy;
use swarm_rl::round::{EvalStats, RoundOutput, Worker, evaluate};
use swarm_worker::genesis::NodeGenesis;
use swarm_worker::layers::OwnModel;
use swarm_worker::local_model::LocalModel;
use swarm_worker::privacy::privatise;

use crate::byzantine::Attack;
use crate::error::SimError;
use crate::ledger::Ledger;
use crate::linkage::{LinkScore, Linkage};
use crate::miner::MinerAttack;

/// The shape of one simulated network.
#[derive(Debug, Clone)]
pub struct NetworkConfig {
    /// Honest workers.
    pub workers: usize,
    /// Run seed: worker `i` trains with seed `seed * 1000 + i`; keys, lateness and noise
    /// come from streams derived from it, so a run is reproducible.
    pub seed: u64,
    /// Probability that an honest update misses its block and lands in the next one.
    pub late_fraction: f64,
    /// Byzantine workers and what they send.
    pub byzantine: Option<(usize, Attack)>,
    /// Training threads (the machine's cores).
    pub threads: usize,
    /// Rounds each worker trains per block (the node's pipelining: the first feeds the
    /// block, the rest are trained while it is mined and go into the next update).
    pub rounds_per_block: usize,
    /// What a worker does while a block is mined ([`Pipeline`]).
    pub pipeline: Pipeline,
    /// Probability that an honest worker publishes nothing this round and keeps its
    /// progress for its next update (random publication times, a defence against
    /// linking its consecutive updates); a stream of its own. The next update's
    /// `samples` still counts only its own round's env steps.
    pub hold_fraction: f64,
    /// A Byzantine miner: the share of blocks it builds (each round's block is its with
    /// this probability, from a stream of its own) and what they aim at.
    pub byzantine_miner: Option<(f64, MinerAttack)>,
    /// Nonces each honest worker hashes per round for its update's proof-of-work shares,
    /// when genesis weighs updates by them (ignored otherwise): the hash rate of one
    /// node in a block interval.
    pub share_nonces: u64,
    /// A Sybil's compute: the Byzantine workers together do this share `beta` of all the
    /// hashing (`share_nonces * workers * beta / (1 - beta)` nonces a round, split evenly
    /// over their pseudonyms) and their updates reach the miner before the honest ones.
    /// `None`: each Byzantine worker hashes as much as an honest one.
    pub byzantine_compute: Option<f64>,
    /// The Byzantine workers publish only every other round, each update carrying the
    /// shares of both rounds' hashing (on the tip's parent and on the tip): the most of
    /// its hashing the consensus weight window lets an attacker put into one block.
    pub byzantine_burst: bool,
    /// Differential privacy at every honest worker: each update clipped to `clip` and
    /// noised with N(0, (noise_multiplier * clip)^2) per value before signing, the noise
    /// kept out of error feedback (swarm-worker's `privacy`), as the node's `--dp-clip` /
    /// `--dp-noise`.
    pub dp: Option<DpNoise>,
    /// Under [`Pipeline::TrainAhead`], the worker trains its next rounds from the block its
    /// node would mine (its own update and each peer's on the tip seen with this
    /// probability, a template of them: `LocalModel::speculate`) instead of from the tip
    /// plus its own update. `None`: the plain train-ahead worker.
    pub foresight: Option<f64>,
    /// Robots that differ: each honest worker's arm is genesis's with its link lengths and
    /// masses drawn from these bands (from a stream of the run seed), and success is
    /// measured on every worker's own arm.
    pub arm_spread: Option<ArmSpread>,
}

/// What a worker does while a block is mined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Pipeline {
    /// Train from the tip, sign, then train `rounds_per_block - 1` more rounds from its
    /// own model that ride in the next update (1: the paper's Algorithm 1).
    #[default]
    Lockstep,
    /// The node's worker: train `rounds_per_block` rounds from its own model (the tip it
    /// last saw plus its own progress) while the block is mined, and sign them on the
    /// next tip as soon as it arrives; no round is trained from the tip first.
    TrainAhead,
}

/// How far simulated robots differ, per link: length `x U(1 - length, 1 + length)`, mass
/// `x mass^U(-1, 1)` (log-uniform in `[1 / mass, mass]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmSpread {
    /// Relative half-width of the link-length band (0.3: +-30 %).
    pub length: f32,
    /// Largest mass factor (2: masses x0.5-2).
    pub mass: f32,
}

impl ArmSpread {
    /// Worker `i`'s arm in a run with seed `seed`.
    pub fn arm(&self, base: &ArmConfig, seed: u64, i: usize) -> ArmConfig {
        let mut rng = ChaCha8Rng::seed_from_u64(seed.rotate_left(29) ^ (0x6172_6d00 + i as u64));
        let mut arm = base.clone();
        for l in &mut arm.link_lengths {
            *l *= 1.0 + self.length * rng.random_range(-1.0f32..=1.0);
        }
        for m in &mut arm.link_masses {
            *m *= self.mass.powf(rng.random_range(-1.0f32..=1.0));
        }
        arm
    }
}

/// The Gaussian mechanism's two settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DpNoise {
    /// L2 norm every update is clipped to.
    pub clip: f64,
    /// Noise standard deviation over `clip`.
    pub noise_multiplier: f64,
}

/// Nonces an honest simulated worker hashes per round (see [`NetworkConfig::share_nonces`]).
pub const DEFAULT_SHARE_NONCES: u64 = 512;

impl NetworkConfig {
    /// `workers` honest workers, no lateness, no attackers, two threads.
    pub fn honest(workers: usize, seed: u64) -> Self {
        Self {
            workers,
            seed,
            late_fraction: 0.0,
            byzantine: None,
            threads: 2,
            rounds_per_block: 1,
            pipeline: Pipeline::Lockstep,
            hold_fraction: 0.0,
            byzantine_miner: None,
            share_nonces: DEFAULT_SHARE_NONCES,
            byzantine_compute: None,
            byzantine_burst: false,
            dp: None,
            foresight: None,
            arm_spread: None,
        }
    }
}

/// The seed of honest worker `i` in a run with seed `run_seed`.
pub fn worker_seed(run_seed: u64, i: usize) -> u64 {
    run_seed.wrapping_mul(1000).wrapping_add(i as u64)
}

/// What one round did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoundReport {
    /// Height of the new block.
    pub height: u64,
    /// Updates the block carries.
    pub updates: u32,
    /// Of those, how many were based on an older block than the parent.
    pub stale: u32,
    /// Env steps the honest workers collected this round.
    pub env_steps: u64,
    /// Training episodes the honest workers finished this round.
    pub episodes: u64,
    /// Their mean return (episode-weighted; 0 if none finished).
    pub mean_return: f32,
    /// Their success rate (episode-weighted).
    pub success_rate: f32,
    /// Wall seconds of the training phase.
    pub train_s: f64,
    /// Wall seconds of signing and the block template (verification, aggregation, apply,
    /// model_root).
    pub chain_s: f64,
    /// L2 norm of the change the block made to the params (0 without a block).
    pub step_norm: f64,
    /// The block was the Byzantine miner's.
    pub byzantine_block: bool,
    /// The block's total aggregation weight (its update count without a share rule).
    pub weight: u64,
    /// Of that, what the Byzantine workers' updates carry.
    pub byzantine_weight: u64,
    /// Byzantine workers' updates in the block.
    pub byzantine_updates: u32,
}

/// One simulated network and its chain.
#[derive(Debug)]
pub struct Swarm {
    genesis: NodeGenesis,
    chain_id: ChainId,
    ledger: Ledger,
    workers: Vec<Worker<ArmEnv>>,
    locals: Vec<LocalModel>,
    /// Each worker's full model: its private layers (genesis `model.shared_layers`).
    own: Vec<OwnModel>,
    rounds_per_block: usize,
    pipeline: Pipeline,
    hold_fraction: f64,
    /// Decides which workers hold their update back (its own stream).
    hold_rng: ChaCha8Rng,
    /// Under [`Pipeline::TrainAhead`], the rounds trained while the last block was
    /// mined: what the next updates carry (their stats and env steps).
    ahead: Vec<RoundOutput>,
    /// [`NetworkConfig::foresight`].
    foresight: Option<f64>,
    /// Decides which peers' updates each foreseeing worker saw (its own stream).
    foresight_rng: ChaCha8Rng,
    /// Each worker's update of this round, if it sent one (whose template it foresees).
    own_ids: Vec<Option<MsgId>>,
    /// The update count of the block each worker trains from when it is not the tip (the
    /// foreseen template's): what its swarm clip reads.
    foreseen: Vec<Option<u32>>,
    byzantine: Option<(usize, Attack)>,
    byzantine_miner: Option<(f64, MinerAttack)>,
    share_nonces: u64,
    byzantine_compute: Option<f64>,
    byzantine_burst: bool,
    /// A bursting attacker held back last round's hashing (on the current tip's parent).
    banked: bool,
    /// Pseudonyms the Byzantine workers signed with, so blocks can be scored.
    byzantine_keys: HashSet<Pseudonym>,
    /// Decides which blocks the Byzantine miner builds (its own stream, so a run with the
    /// miner keeps the honest side's randomness).
    miner_chance: ChaCha8Rng,
    genesis_params: Vec<f32>,
    late_fraction: f64,
    threads: usize,
    dp: Option<DpNoise>,
    /// The DP noise (its own stream, so a run with DP keeps the rest's randomness).
    dp_rng: ChaCha8Rng,
    /// Messages that missed the last block (late, or cut by `max_updates`).
    pending: Vec<UpdateMsg>,
    /// The direction attacker on the honest workers' published updates.
    linkage: Linkage,
    keys: ChaCha20Rng,
    chance: ChaCha8Rng,
    policy: Policy,
    eval_env: ArmEnv,
    /// Each worker's own arm, when success is measured on them (robots that differ, or
    /// private layers): evaluation then pools the workers' own models on their own arms.
    own_eval: Option<Vec<ArmEnv>>,
}

impl Swarm {
    /// A network on `genesis` (block 0 as the tip) with `cfg`'s workers.
    ///
    /// # Errors
    /// `Config` for zero workers or threads or a lateness outside [0, 1); rl errors
    /// building the arms or workers.
    pub fn new(genesis: NodeGenesis, cfg: &NetworkConfig) -> Result<Self, SimError> {
        if cfg.workers == 0 {
            return Err(SimError::config("workers", "at least one honest worker"));
        }
        if cfg.threads == 0 {
            return Err(SimError::config("threads", "at least one"));
        }
        if cfg.rounds_per_block == 0 {
            return Err(SimError::config("rounds_per_block", "at least one"));
        }
        if let Some(beta) = cfg.byzantine_compute
            && !(0.0..1.0).contains(&beta)
        {
            return Err(SimError::config(
                "byzantine_compute",
                format!("{beta} not in [0, 1)"),
            ));
        }
        if !(0.0..1.0).contains(&cfg.hold_fraction) {
            return Err(SimError::config(
                "hold_fraction",
                format!("{} not in [0, 1)", cfg.hold_fraction),
            ));
        }
        if !(0.0..1.0).contains(&cfg.late_fraction) {
            return Err(SimError::config(
                "late_fraction",
                format!("{} not in [0, 1)", cfg.late_fraction),
            ));
        }
        if let Some(q) = cfg.foresight {
            if !(0.0..=1.0).contains(&q) {
                return Err(SimError::config("foresight", format!("{q} not in [0, 1]")));
            }
            if cfg.pipeline != Pipeline::TrainAhead {
                return Err(SimError::config(
                    "foresight",
                    "only for the train-ahead pipeline",
                ));
            }
        }
        if let Some(dp) = cfg.dp {
            check_dp(dp, &genesis)?;
        }
        let ppo = &genesis.ppo;
        let arms: Vec<ArmConfig> = (0..cfg.workers)
            .map(|i| match cfg.arm_spread {
                Some(spread) => spread.arm(&genesis.arm, cfg.seed, i),
                None => genesis.arm.clone(),
            })
            .collect();
        let workers = arms
            .iter()
            .enumerate()
            .map(|(i, arm)| {
                let envs = (0..ppo.num_envs)
                    .map(|_| ArmEnv::new(arm.clone()))
                    .collect::<Result<Vec<_>, _>>()?;
                Worker::new(envs, &genesis.model, ppo, worker_seed(cfg.seed, i))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let own_model = genesis
            .own_model()
            .map_err(|e| SimError::config("genesis", e.to_string()))?;
        let own_eval = if cfg.arm_spread.is_some() || !genesis.layers.is_all() {
            Some(
                arms.into_iter()
                    .map(ArmEnv::new)
                    .collect::<Result<Vec<_>, _>>()?,
            )
        } else {
            None
        };
        let policy = Policy::new(&genesis.spec, &genesis.model)?;
        let eval_env = ArmEnv::new(genesis.arm.clone())?;
        let stream = |tag: u64| cfg.seed.rotate_left(17) ^ tag;
        let ledger = Ledger::new(&genesis.genesis);
        let start = LocalModel::new(ledger.tip().hash(), ledger.tip_state().params());
        let genesis_params = ledger.tip_state().params().to_vec();
        Ok(Self {
            chain_id: genesis.genesis.chain_id(),
            locals: vec![start; workers.len()],
            own: vec![own_model; workers.len()],
            rounds_per_block: cfg.rounds_per_block,
            pipeline: cfg.pipeline,
            hold_fraction: cfg.hold_fraction,
            hold_rng: ChaCha8Rng::seed_from_u64(stream(0x686f_6c64)),
            ahead: Vec::new(),
            foresight: cfg.foresight,
            foresight_rng: ChaCha8Rng::seed_from_u64(stream(0x7365_656e)),
            own_ids: vec![None; workers.len()],
            foreseen: vec![None; workers.len()],
            ledger,
            workers,
            byzantine: cfg.byzantine,
            byzantine_miner: cfg.byzantine_miner,
            share_nonces: cfg.share_nonces,
            byzantine_compute: cfg.byzantine_compute,
            byzantine_burst: cfg.byzantine_burst,
            banked: false,
            byzantine_keys: HashSet::new(),
            miner_chance: ChaCha8Rng::seed_from_u64(stream(0x6d69_6e65)),
            genesis_params,
            late_fraction: cfg.late_fraction,
            threads: cfg.threads,
            dp: cfg.dp,
            dp_rng: ChaCha8Rng::seed_from_u64(stream(0x6e6f_6973)),
            pending: Vec::new(),
            linkage: Linkage::default(),
            keys: ChaCha20Rng::seed_from_u64(stream(0x6b65_7973)),
            chance: ChaCha8Rng::seed_from_u64(stream(0x6c61_7465)),
            policy,
            eval_env,
            own_eval,
            genesis,
        })
    }

    /// The genesis this network runs on.
    pub fn genesis(&self) -> &NodeGenesis {
        &self.genesis
    }

    /// How often the direction attacker linked an honest worker's update to its next one,
    /// and chance (`crate::linkage`); `None` before a worker published twice.
    pub fn linkage(&self) -> Option<LinkScore> {
        self.linkage.accuracy()
    }

    /// The chain so far.
    pub fn ledger(&self) -> &Ledger {
        &self.ledger
    }

    /// The global model (the tip state's params).
    pub fn global_params(&self) -> &[f32] {
        self.ledger.tip_state().params()
    }

    /// Honest worker `i`'s full model (its private layers with the shared ones it last
    /// trained), if there is such a worker.
    pub fn own_model(&self, i: usize) -> Option<&OwnModel> {
        self.own.get(i)
    }

    /// Honest workers.
    pub fn honest_workers(&self) -> usize {
        self.workers.len()
    }

    /// Deterministic evaluation of the global model (rl's `evaluate` on a genesis arm).
    ///
    /// # Errors
    /// rl errors (a parameter count mismatch cannot happen on a genesis-built network).
    pub fn evaluate(&mut self, episodes: usize, seed: u64) -> Result<EvalStats, SimError> {
        let params = self.ledger.tip_state().params();
        if let Some(envs) = &mut self.own_eval {
            return evaluate_own(&self.policy, params, &mut self.own, envs, episodes, seed);
        }
        Ok(evaluate(
            &self.policy,
            params,
            &mut self.eval_env,
            episodes,
            seed,
        )?)
    }

    /// One round (module docs).
    ///
    /// # Errors
    /// A training error, or a block the chain's rules reject (e.g. a non-finite state).
    pub fn round(&mut self) -> Result<RoundReport, SimError> {
        let tip = *self.ledger.tip();
        let base = tip.hash();

        // 1. Local training from the local models, rebased on the tip (pipelined: the
        // rounds trained during the last block are signed first, then the next ones are
        // trained from the worker's own model while this block is mined).
        let started = Instant::now();
        let global = self.ledger.tip_state().params();
        for local in &mut self.locals {
            local.rebase(base, global);
        }
        self.foreseen.iter_mut().for_each(|b| *b = None);
        let (mut outputs, on_time, late, mut chain_s) = match self.pipeline {
            Pipeline::TrainAhead => {
                let ahead = std::mem::take(&mut self.ahead);
                let signing = Instant::now();
                let (on_time, late) = self.sign_updates(&tip, &ahead);
                self.foresee(&tip, &on_time, &late)?;
                (Vec::new(), on_time, late, signing.elapsed().as_secs_f64())
            }
            Pipeline::Lockstep => {
                let outputs = self.train_all()?;
                // 2.-3. Sign, and let some updates miss this block.
                let signing = Instant::now();
                let (on_time, late) = self.sign_updates(&tip, &outputs);
                (outputs, on_time, late, signing.elapsed().as_secs_f64())
            }
        };
        let mut train_s = started.elapsed().as_secs_f64() - chain_s;

        // What the workers do while the block is on its way (pipelining).
        let started = Instant::now();
        let ahead = match self.pipeline {
            Pipeline::Lockstep => self.rounds_per_block.saturating_sub(1),
            Pipeline::TrainAhead => self.rounds_per_block,
        };
        for _ in 0..ahead {
            outputs.extend(self.train_all()?);
        }
        train_s += started.elapsed().as_secs_f64();

        // 4.-5. The block, if the candidates make one: the Byzantine miner's, or from the
        // honest candidates.
        let started = Instant::now();
        let before = self.ledger.tip_state().params().to_vec();
        let block = match self.byzantine_miner {
            Some((share, attack)) if self.miner_chance.random_bool(share) => {
                self.seal_attacker_block(&tip, attack, on_time, late)?
            }
            _ => self.seal_block(&tip, on_time, late)?,
        };
        let step_norm = if block.is_some() {
            let after = self.ledger.tip_state().params();
            let step: Vec<f32> = after.iter().zip(&before).map(|(&a, &b)| a - b).collect();
            swarm_chain::validate::l2_norm(&step)
        } else {
            0.0
        };
        chain_s += started.elapsed().as_secs_f64();
        let mut r = report(&outputs, block, tip.height, train_s, chain_s);
        r.step_norm = step_norm;
        if self.pipeline == Pipeline::TrainAhead {
            self.ahead = outputs;
        }
        Ok(r)
    }

    /// One round of every honest worker ([`train_all`]), from the tip's block (or the one
    /// it foresaw).
    fn train_all(&mut self) -> Result<Vec<RoundOutput>, SimError> {
        let tip = self.ledger.tip().update_count;
        let counts: Vec<u32> = self.foreseen.iter().map(|b| b.unwrap_or(tip)).collect();
        train_all(
            &mut self.workers,
            &mut self.locals,
            &mut self.own,
            &counts,
            self.threads,
        )
    }

    /// Nonces all honest workers hash in a round together: the yardstick for an
    /// attacker's compute share.
    fn honest_nonces(&self) -> f64 {
        self.share_nonces as f64 * self.workers.len() as f64
    }

    /// The Byzantine miner's block on `tip`: `max_updates` copies of its crafted vector
    /// under fresh pseudonyms, carrying the shares of its hashing when genesis weighs by
    /// them, through the template (so it is valid). The round's honest
    /// messages stay candidates for the next block, as they stay in honest mempools.
    fn seal_attacker_block(
        &mut self,
        tip: &SealedHeader,
        attack: MinerAttack,
        on_time: Vec<UpdateMsg>,
        late: Vec<UpdateMsg>,
    ) -> Result<Option<Sealed>, SimError> {
        let cfg = self.genesis.genesis.config();
        let copies = usize::try_from(cfg.limits.max_updates).unwrap_or(1);
        let (rule, max_norm) = (cfg.aggregation, cfg.limits.max_update_norm);
        let honest: Vec<&[f32]> = on_time.iter().map(UpdateMsg::update).collect();
        let v = attack.craft(
            &honest,
            self.ledger.tip_state().params(),
            &self.genesis_params,
            rule,
            copies,
            max_norm,
        );
        // What the chain reads is the codec's decoding: a lossy codec can round a vector
        // crafted at the norm bound just past it, and the template would drop every copy.
        let v = fit_decoded_norm(cfg.codec, &tip.hash(), v, max_norm);
        let stats = on_time.first().map(|m| (m.samples(), m.stats()));
        self.pending.extend(on_time);
        self.pending.extend(late);
        let Some((samples, stats)) = stats.filter(|_| !v.is_empty()) else {
            return Ok(None);
        };
        // Its hashing: the share `f` of all of it (the honest workers' `share_nonces` each
        // are the rest), banked over the two intervals a block counts (on the tip's parent
        // and on the tip) and split over its copies: the most weight a block of its own can
        // carry.
        let honest = self.honest_nonces();
        let f = self.byzantine_miner.map_or(0.0, |(f, _)| f.min(0.99));
        let nonces = (honest * f / (1.0 - f) / copies.max(1) as f64).round() as u64;
        let mut work = vec![(*tip, nonces)];
        if let Some(parent) = self.ledger.header(&tip.parent) {
            work.push((parent, nonces));
        }
        let weighs_shares = self.genesis.genesis.limits().shares.is_some();
        let mut msgs: Vec<UpdateMsg> = (0..copies)
            .map(|_| self.sign(&work, v.clone(), samples, stats).0)
            .collect();
        // Under a share rule an update without a share is invalid: a miner with little
        // hashing (f = 0.01 leaves each of 8 copies a nonce or two) keeps the copies that
        // found one, or puts all its hashing into one copy, or builds nothing this time.
        if weighs_shares {
            msgs.retain(|m| !m.shares().is_empty());
            if msgs.is_empty() {
                let all: Vec<(SealedHeader, u64)> = work
                    .iter()
                    .map(|(h, n)| (*h, n.saturating_mul(copies as u64)))
                    .collect();
                let one = self.sign(&all, v, samples, stats).0;
                if one.shares().is_empty() {
                    return Ok(None);
                }
                msgs.push(one);
            }
        }
        let now_ms = tip.timestamp_ms.saturating_add(
            self.genesis
                .genesis
                .config()
                .difficulty
                .asert
                .target_block_ms(),
        );
        let template = build_template(
            &self.genesis.genesis,
            &self.ledger,
            tip,
            self.ledger.tip_state(),
            msgs,
            now_ms,
        )?;
        let sealed = Sealed {
            height: template.header.height,
            updates: template.header.update_count,
            stale: 0,
            byzantine: true,
            weight: self.weigh(&template.msgs, template.header.height),
        };
        self.ledger.push(template);
        Ok(Some(sealed))
    }

    /// The round's messages on `tip`: each honest worker's progress since its last update,
    /// then the Byzantine ones crafted from them (first, for a Sybil with its own compute);
    /// split into those that make this block and the late ones that reach the next.
    fn sign_updates(
        &mut self,
        tip: &SealedHeader,
        outputs: &[RoundOutput],
    ) -> (Vec<UpdateMsg>, Vec<UpdateMsg>) {
        let max_norm = self.genesis.genesis.limits().max_update_norm;
        let mut on_time = Vec::with_capacity(outputs.len());
        let mut late = Vec::new();
        let mut published = Vec::with_capacity(outputs.len());
        self.own_ids.iter_mut().for_each(|id| *id = None);
        for (i, out) in outputs.iter().enumerate() {
            let Some(local) = self.locals.get_mut(i) else {
                continue;
            };
            if self.hold_fraction > 0.0 && self.hold_rng.random_bool(self.hold_fraction) {
                continue;
            }
            let Some(mut update) = local.pending_update(max_norm) else {
                continue;
            };
            let noise = self
                .dp
                .map(|dp| privatise(&mut update, dp.clip, dp.noise_multiplier, &mut self.dp_rng));
            let work = [(*tip, self.share_nonces)];
            let (msg, _) = self.sign(&work, update, out.env_steps, stats_of(out));
            // What the chain will read (a lossy codec's decoding): the rest of the
            // progress stays local and goes out with the next update (error feedback),
            // the DP noise not.
            if let Some(local) = self.locals.get_mut(i) {
                match &noise {
                    Some(n) => local.sent(&n.without_noise(msg.update())),
                    None => local.sent(msg.update()),
                }
            }
            published.push((i, msg.update().to_vec()));
            if let Some(id) = self.own_ids.get_mut(i) {
                *id = Some(msg.id());
            }
            // 3. Some updates miss this block and reach the next.
            if self.late_fraction > 0.0 && self.chance.random_bool(self.late_fraction) {
                late.push(msg);
            } else {
                on_time.push(msg);
            }
        }
        self.linkage.observe(&published);
        if let Some((count, attack)) = self.byzantine {
            // A burst: this round's hashing is banked for the next (its shares sit on
            // this tip, the next block's grandparent).
            if self.byzantine_burst && !self.banked {
                self.banked = true;
                return (on_time, late);
            }
            let (samples, stats) = outputs
                .first()
                .map(|o| (o.env_steps, stats_of(o)))
                .unwrap_or_default();
            let nonces = match self.byzantine_compute {
                None => self.share_nonces,
                Some(beta) => {
                    let all = self.honest_nonces();
                    let theirs = all * beta / (1.0 - beta);
                    (theirs / count.max(1) as f64).round() as u64
                }
            };
            let mut work = vec![(*tip, nonces)];
            if std::mem::take(&mut self.banked)
                && let Some(parent) = self.ledger.header(&tip.parent)
            {
                work.push((parent, nonces));
            }
            let honest: Vec<&[f32]> = published.iter().map(|(_, v)| v.as_slice()).collect();
            let mut crafted = Vec::with_capacity(count);
            for _ in 0..count {
                let ratio = self.genesis.genesis.limits().max_norm_to_median;
                let v = attack.craft(&honest, max_norm, ratio, &mut self.chance);
                let (msg, pseudonym) = self.sign(&work, v, samples, stats);
                self.byzantine_keys.insert(pseudonym);
                crafted.push(msg);
            }
            if self.byzantine_compute.is_some() {
                crafted.append(&mut on_time);
                on_time = crafted;
            } else {
                on_time.append(&mut crafted);
            }
        }
        (on_time, late)
    }

    /// The template on `tip` from `candidates`, ordered as the node's miner offers them:
    /// the heaviest first (a stable sort: among equals, the first to arrive); without
    /// share weights, those on the tip first (`mempool::candidates`).
    fn template(
        &self,
        tip: &SealedHeader,
        candidates: &mut [UpdateMsg],
    ) -> Result<Template, ChainError> {
        let base = tip.hash();
        if self.genesis.genesis.limits().shares.is_some() {
            let (g, height) = (&self.genesis.genesis, tip.height.saturating_add(1));
            candidates.sort_by_key(|m| std::cmp::Reverse(swarm_chain::share::weight(g, m, height)));
        } else {
            candidates.sort_by_key(|m| m.base() != base);
        }
        let now_ms = tip.timestamp_ms.saturating_add(
            self.genesis
                .genesis
                .config()
                .difficulty
                .asert
                .target_block_ms(),
        );
        build_template(
            &self.genesis.genesis,
            &self.ledger,
            tip,
            self.ledger.tip_state(),
            candidates.iter().cloned(),
            now_ms,
        )
    }

    /// [`NetworkConfig::foresight`]: each worker that sent an update this round moves its
    /// local model onto the template its node would mine from what it has seen: its own
    /// update first, the updates left from earlier blocks, and each peer's update of this
    /// round with the foresight's probability.
    fn foresee(
        &mut self,
        tip: &SealedHeader,
        on_time: &[UpdateMsg],
        late: &[UpdateMsg],
    ) -> Result<(), SimError> {
        let Some(seen) = self.foresight else {
            return Ok(());
        };
        for i in 0..self.locals.len() {
            let Some(own) = self.own_ids.get(i).copied().flatten() else {
                continue;
            };
            let round = || on_time.iter().chain(late);
            let mut view: Vec<UpdateMsg> = round().filter(|m| m.id() == own).cloned().collect();
            view.extend(self.pending.iter().cloned());
            for m in round().filter(|m| m.id() != own) {
                if self.foresight_rng.random_bool(seen) {
                    view.push(m.clone());
                }
            }
            match self.template(tip, &mut view) {
                Ok(t) => {
                    if let Some(local) = self.locals.get_mut(i) {
                        local.speculate(t.state.params());
                    }
                    if let Some(b) = self.foreseen.get_mut(i) {
                        *b = Some(t.header.update_count);
                    }
                }
                Err(ChainError::TooFewUpdates { .. }) => {}
                Err(e) => return Err(e.into()),
            }
        }
        Ok(())
    }

    /// Steps 4 and 5: the block template over the waiting and on-time messages (the
    /// validators' rules, the genesis aggregation and server optimizer), and the block
    /// joins the ledger as the new tip. What the block did, or `None` when too few updates
    /// were left (rule 6c dropped some): as a miner would, wait a round for more, everything
    /// stays a candidate.
    fn seal_block(
        &mut self,
        tip: &SealedHeader,
        on_time: Vec<UpdateMsg>,
        late: Vec<UpdateMsg>,
    ) -> Result<Option<Sealed>, SimError> {
        let base = tip.hash();
        let mut candidates = std::mem::take(&mut self.pending);
        candidates.extend(on_time);
        let template = match self.template(tip, &mut candidates) {
            Ok(t) => t,
            Err(swarm_chain::ChainError::TooFewUpdates { .. }) => {
                self.pending = candidates;
                self.pending.extend(late);
                return Ok(None);
            }
            Err(e) => return Err(e.into()),
        };
        let included: std::collections::HashSet<_> =
            template.msgs.iter().map(UpdateMsg::id).collect();
        let stale = template.msgs.iter().filter(|m| m.base() != base).count();
        // A fresh message cut by max_updates may still make the next block.
        self.pending = late;
        self.pending.extend(
            candidates
                .into_iter()
                .filter(|m| m.base() == base && !included.contains(&m.id())),
        );
        let sealed = Sealed {
            height: template.header.height,
            updates: template.header.update_count,
            stale: u32::try_from(stale).unwrap_or(u32::MAX),
            byzantine: false,
            weight: self.weigh(&template.msgs, template.header.height),
        };
        self.ledger.push(template);
        Ok(Some(sealed))
    }

    /// An `UpdateMsg` on the first of `work`'s headers (the tip), signed by a fresh key (a
    /// new pseudonym every message), with the proof-of-work shares its hashing finds when
    /// genesis weighs updates by shares (`work`: each parent and the nonces hashed on it;
    /// at most the cap, the lowest hashes); and its pseudonym.
    fn sign(
        &mut self,
        work: &[(SealedHeader, u64)],
        update: Vec<f32>,
        samples: u64,
        stats: UpdateStats,
    ) -> (UpdateMsg, Pseudonym) {
        let base = work.first().map_or(BlockHash::ZERO, |(h, _)| h.hash());
        let mut secret = [0u8; 32];
        self.keys.fill_bytes(&mut secret);
        let key = SigningKey::from_bytes(&secret);
        secret.fill(0);
        let pseudonym = key.verifying_key().to_bytes();
        let g = &self.genesis.genesis;
        let cap = g.limits().shares.map_or(0, |r| {
            usize::try_from(r.max_per_update).unwrap_or(usize::MAX)
        });
        let mut shares: Vec<SealedHeader> = work
            .iter()
            .flat_map(|(parent, nonces)| {
                swarm_chain::share::mine(g, parent, pseudonym, 0..*nonces, cap)
            })
            .collect();
        shares.sort_by_key(|s| s.hash().to_bytes());
        shares.truncate(cap);
        let msg = UpdateMsg::sign_with(
            UpdateParts {
                chain_id: self.chain_id,
                base,
                pseudonym,
                update,
                samples,
                stats,
                shares,
            },
            g.config().codec,
            &key,
        );
        (msg, pseudonym)
    }

    /// The aggregation weight of `msgs` in a block at `height`: in all, and the Byzantine
    /// workers' part, and how many of them are theirs.
    fn weigh(&self, msgs: &[UpdateMsg], height: u64) -> Weight {
        let mut w = Weight::default();
        for m in msgs {
            let x = swarm_chain::share::weight(&self.genesis.genesis, m, height);
            w.total += x;
            if self.byzantine_keys.contains(m.pseudonym()) {
                w.byzantine += x;
                w.byzantine_updates += 1;
            }
        }
        w
    }
}

/// What a block's updates weigh (see [`Swarm::weigh`]).
#[derive(Debug, Clone, Copy, Default)]
struct Weight {
    total: u64,
    byzantine: u64,
    byzantine_updates: u32,
}

/// The statistics a worker's message reports (as the node's worker fills them).
fn stats_of(out: &RoundOutput) -> UpdateStats {
    UpdateStats {
        episodes: u32::try_from(out.episodes.episodes).unwrap_or(u32::MAX),
        mean_return: out.episodes.mean_return,
        success_rate: out.episodes.success_rate,
    }
}

/// What a round's block was.
#[derive(Debug, Clone, Copy)]
struct Sealed {
    height: u64,
    updates: u32,
    stale: u32,
    byzantine: bool,
    weight: Weight,
}

/// The round's report: the block (`None`: no block this round, the tip stays at
/// `tip_height`) and the honest workers' training, episode-weighted.
fn report(
    outputs: &[RoundOutput],
    block: Option<Sealed>,
    tip_height: u64,
    train_s: f64,
    chain_s: f64,
) -> RoundReport {
    let episodes: usize = outputs.iter().map(|o| o.episodes.episodes).sum();
    let env_steps = outputs.iter().map(|o| o.env_steps).sum();
    let Some(block) = block else {
        return RoundReport {
            height: tip_height,
            updates: 0,
            stale: 0,
            env_steps,
            episodes: episodes as u64,
            mean_return: 0.0,
            success_rate: 0.0,
            train_s,
            chain_s,
            step_norm: 0.0,
            byzantine_block: false,
            weight: 0,
            byzantine_weight: 0,
            byzantine_updates: 0,
        };
    };
    let weighted = |f: fn(&RoundOutput) -> f32| {
        if episodes == 0 {
            return 0.0;
        }
        let total: f64 = outputs
            .iter()
            .map(|o| f64::from(f(o)) * o.episodes.episodes as f64)
            .sum();
        #[allow(clippy::cast_possible_truncation)] // a mean of f32 values
        let mean = (total / episodes as f64) as f32;
        mean
    };
    RoundReport {
        height: block.height,
        updates: block.updates,
        stale: block.stale,
        env_steps,
        episodes: episodes as u64,
        mean_return: weighted(|o| o.episodes.mean_return),
        success_rate: weighted(|o| o.episodes.success_rate),
        train_s,
        chain_s,
        step_norm: 0.0,
        byzantine_block: block.byzantine,
        weight: block.weight.total,
        byzantine_weight: block.weight.byzantine,
        byzantine_updates: block.weight.byzantine_updates,
    }
}

/// One round of every worker from its local model, `threads` workers at a time
/// (contiguous chunks, one scoped thread each), the local model then holding what it
/// trained; outputs in worker order. `block_updates` holds, per worker, the update count
/// of the block it trains from (what a swarm-following clip reads).
fn train_all(
    workers: &mut [Worker<ArmEnv>],
    locals: &mut [LocalModel],
    own: &mut [OwnModel],
    block_updates: &[u32],
    threads: usize,
) -> Result<Vec<RoundOutput>, SimError> {
    let chunk = workers.len().div_ceil(threads).max(1);
    std::thread::scope(|s| {
        let handles: Vec<_> = workers
            .chunks_mut(chunk)
            .zip(locals.chunks_mut(chunk))
            .zip(own.chunks_mut(chunk))
            .zip(block_updates.chunks(chunk))
            .map(|(((ws, ls), os), ns)| {
                s.spawn(move || {
                    ws.iter_mut()
                        .zip(ls.iter_mut())
                        .zip(os.iter_mut())
                        .zip(ns)
                        .map(|(((w, l), o), &n)| {
                            let out = w.run_round_in(o.with_shared(l.params()), n)?;
                            l.trained(o.trained(out.params.clone()));
                            Ok(out)
                        })
                        .collect::<Result<Vec<_>, swarm_rl::RlError>>()
                })
            })
            .collect();
        let mut outputs = Vec::new();
        for h in handles {
            outputs.extend(h.join().map_err(|_| SimError::WorkerPanicked)??);
        }
        Ok(outputs)
    })
}

/// Every worker's own model (the tip's shared layers with its private ones) on its own
/// arm, `ceil(episodes / workers)` episodes each (seed `seed + i` for worker `i`), pooled:
/// about as many episodes as one evaluation of the global model, spread over the robots.
fn evaluate_own(
    policy: &Policy,
    shared: &[f32],
    own: &mut [OwnModel],
    envs: &mut [ArmEnv],
    episodes: usize,
    seed: u64,
) -> Result<EvalStats, SimError> {
    let each = episodes.div_ceil(envs.len().max(1)).max(1);
    let (mut n, mut success, mut ret, mut len) = (0usize, 0.0f64, 0.0f64, 0.0f64);
    for (i, (o, env)) in own.iter_mut().zip(envs.iter_mut()).enumerate() {
        let s = evaluate(
            policy,
            o.with_shared(shared),
            env,
            each,
            seed.wrapping_add(i as u64),
        )?;
        let k = s.episodes as f64;
        n += s.episodes;
        success += f64::from(s.success_rate) * k;
        ret += f64::from(s.mean_return) * k;
        len += f64::from(s.mean_length) * k;
    }
    let k = (n as f64).max(1.0);
    #[allow(clippy::cast_possible_truncation)] // means of f32 values
    Ok(EvalStats {
        episodes: n,
        success_rate: (success / k) as f32,
        mean_return: (ret / k) as f32,
        mean_length: (len / k) as f32,
    })
}

/// Refuses DP settings whose noise alone takes every update past genesis
/// `max_update_norm` (the noise's norm is `sigma * clip * sqrt(n)` within a percent).
fn check_dp(dp: DpNoise, genesis: &NodeGenesis) -> Result<(), SimError> {
    let n = genesis.genesis.config().model.param_count;
    let max = genesis.genesis.limits().max_update_norm;
    let fits = swarm_worker::privacy::noise_fits(dp.clip, dp.noise_multiplier, n, max);
    if !(dp.clip > 0.0 && dp.noise_multiplier >= 0.0) || fits.is_err() {
        return Err(SimError::config(
            "dp",
            format!(
                "clip {} with noise multiplier {}: noise norm ~{:.1} over {n} values \
                 against max_update_norm {max}",
                dp.clip,
                dp.noise_multiplier,
                fits.err().unwrap_or(0.0)
            ),
        ));
    }
    Ok(())
}

/// `v`, an update on `base`, scaled down, if need be, until the values `codec` decodes it
/// to are within `max_norm` (the per-update bound the chain checks on the decoded values).
fn fit_decoded_norm(
    codec: swarm_chain::codec::UpdateCodec,
    base: &swarm_chain::hash::BlockHash,
    v: Vec<f32>,
    max_norm: f64,
) -> Vec<f32> {
    let mut v = v;
    for _ in 0..8 {
        let (_, decoded) = swarm_chain::codec::pack(codec, base, v.clone());
        let norm = swarm_chain::validate::l2_norm(&decoded);
        if norm <= max_norm {
            return v;
        }
        let k = (max_norm / norm * (1.0 - 1e-4)) as f32;
        v.iter_mut().for_each(|x| *x *= k);
    }
    v
}
