//! The arm: determinism, the reward and termination rules, observation bounds, target
//! reachability, the config's validation and overrides, and a scripted controller that
//! proves the task solvable with the default config.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use swarm_rl::RlError;
use swarm_rl::arm::task::{
    self, RewardRule, Tally, distance, forward_kinematics, obs_index, paper_failed, paper_reward,
    score_step,
};
use swarm_rl::arm::{
    ActionMode, ArmConfig, ArmEnv, NUM_JOINTS, OBS_DIM, RewardMode, SPATIAL_OBS_DIM,
};
use swarm_rl::env::{ActionRef, ActionSpace, Env, Transition};

fn env(cfg: ArmConfig) -> ArmEnv {
    ArmEnv::new(cfg).expect("valid config")
}

/// The default config and its spatial twin.
fn both_layouts() -> [ArmConfig; 2] {
    [
        ArmConfig::default(),
        ArmConfig {
            planar: false,
            ..ArmConfig::default()
        },
    ]
}

/// A cheap deterministic action sequence (an LCG), so tests need no policy.
fn pseudo_actions(seed: u64, n: usize) -> Vec<[u32; 3]> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            std::array::from_fn(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 33) % 3) as u32
            })
        })
        .collect()
}

/// Runs one episode (up to `n` steps) and returns every observation and transition bit
/// pattern.
fn trace(arm: &mut ArmEnv, seed: u64, actions: &[[u32; 3]]) -> Vec<u32> {
    let mut obs = vec![0.0f32; arm.spec().obs_dim];
    arm.reset(seed, &mut obs);
    let mut out: Vec<u32> = obs.iter().map(|v| v.to_bits()).collect();
    for a in actions {
        let t = arm.step(ActionRef::Discrete(a), &mut obs);
        out.extend(obs.iter().map(|v| v.to_bits()));
        out.push(t.reward.to_bits());
        out.push(u32::from(t.terminated) | u32::from(t.truncated) << 1 | u32::from(t.success) << 2);
    }
    out
}

#[test]
fn same_seed_same_episode_bit_for_bit_even_after_other_episodes() {
    let cfg = ArmConfig {
        reward_mode: RewardMode::Dense,
        ..ArmConfig::default()
    };
    let actions = pseudo_actions(7, 60);
    let mut a = env(cfg.clone());
    let first = trace(&mut a, 42, &actions);
    // Other episodes on the same instance, then the same seed again.
    for s in 0..5 {
        trace(&mut a, 1000 + s, &pseudo_actions(s, 80));
    }
    let again = trace(&mut a, 42, &actions);
    assert_eq!(first, again, "same seed on a used instance diverged");
    let mut b = env(cfg);
    assert_eq!(
        first,
        trace(&mut b, 42, &actions),
        "a fresh instance diverged"
    );
    // And the seed matters.
    assert_ne!(first, trace(&mut b, 43, &actions));
}

#[test]
fn sim_end_effector_matches_forward_kinematics() {
    for cfg in both_layouts() {
        let mut arm = env(cfg.clone());
        let mut obs = vec![0.0; cfg.obs_dim()];
        arm.reset(3, &mut obs);
        let s = arm.state();
        let fk = forward_kinematics(cfg.planar, &cfg.link_lengths, &s.q);
        assert!(
            distance(fk, s.ee) < 1e-5,
            "start: sim {:?} vs fk {fk:?}",
            s.ee
        );
        // Start angles are home plus at most init_noise.
        for i in 0..NUM_JOINTS {
            assert!((s.q[i] - cfg.home_angles[i]).abs() <= cfg.init_noise + 1e-6);
        }
        let mut moved = 0.0f32;
        for a in pseudo_actions(5, 40) {
            arm.step(ActionRef::Discrete(&a), &mut obs);
            let s = arm.state();
            let fk = forward_kinematics(cfg.planar, &cfg.link_lengths, &s.q);
            assert!(distance(fk, s.ee) < 1e-4, "sim {:?} vs fk {fk:?}", s.ee);
            moved = moved.max(s.q.iter().map(|q| q.abs()).fold(0.0, f32::max));
            if cfg.planar {
                assert_eq!(s.ee[2], 0.0);
            }
        }
        assert!(moved > 0.3, "the joints barely moved ({moved} rad)");
    }
}

#[test]
fn reset_starts_at_rest_at_the_seeds_start_angles() {
    for layout in both_layouts() {
        // A non-symmetric home pose, so a joint mix-up would show.
        let cfg = ArmConfig {
            home_angles: [0.3, -0.5, 1.0],
            ..layout
        };
        let mut arm = env(cfg.clone());
        let mut obs = vec![0.0; cfg.obs_dim()];
        for seed in [0, 1, 99] {
            arm.reset(seed, &mut obs);
            let expected = task::sample_start(&cfg, &mut ChaCha8Rng::seed_from_u64(seed));
            let s = arm.state();
            assert_eq!(s.q, expected, "seed {seed}");
            assert_eq!(arm.joint_targets(), expected);
            assert_eq!(s.qd, [0.0; 3]);
            assert_eq!(arm.steps(), 0);
            // Holding still keeps the arm (nearly) where it is.
            arm.step(ActionRef::Discrete(&[1, 1, 1]), &mut obs);
            let moved = distance(arm.state().ee, s.ee);
            assert!(moved < 1e-3, "seed {seed}: drifted {moved} m while holding");
        }
    }
    let arm = env(ArmConfig::default());
    assert_eq!(arm.spec().action, ActionSpace::Discrete(vec![3, 3, 3]));
    assert_eq!(arm.spec().obs_dim, OBS_DIM);
}

#[test]
fn motors_track_their_targets_within_limits() {
    let cfg = ArmConfig::default();
    let mut arm = env(cfg.clone());
    let mut obs = [0.0; OBS_DIM];
    arm.reset(11, &mut obs);
    // Push every joint up for many steps: the targets saturate at the upper limit and
    // the joints follow them there.
    for _ in 0..80 {
        arm.step(ActionRef::Discrete(&[2, 2, 2]), &mut obs);
    }
    let (s, t) = (arm.state(), arm.joint_targets());
    for (i, (&q, &target)) in s.q.iter().zip(&t).enumerate() {
        assert_eq!(target, cfg.joint_limits[i][1]);
        assert!(
            (q - target).abs() < 0.05,
            "joint {i}: q {q} target {target}"
        );
    }
    // One decrease step moves each joint by about action_step in one control period.
    let before = arm.state().q;
    arm.step(ActionRef::Discrete(&[0, 0, 0]), &mut obs);
    arm.step(ActionRef::Discrete(&[1, 1, 1]), &mut obs);
    let after = arm.state().q;
    for i in 0..NUM_JOINTS {
        let moved = before[i] - after[i];
        assert!(
            (moved - cfg.action_step).abs() < 0.3 * cfg.action_step,
            "joint {i} moved {moved}, step {}",
            cfg.action_step
        );
    }
}

#[test]
fn observations_stay_bounded_and_match_the_layout() {
    for layout in both_layouts() {
        for (mode, observe) in [
            (ActionMode::Discrete, true),
            (ActionMode::Continuous, true),
            (ActionMode::Discrete, false),
        ] {
            let cfg = ArmConfig {
                action_mode: mode,
                observe_motor_targets: observe,
                ..layout.clone()
            };
            let (reach, dims) = (cfg.reach(), cfg.position_dims());
            let mut arm = env(cfg.clone());
            let n = arm.spec().obs_dim;
            let expected = match (cfg.planar, observe) {
                (true, true) => OBS_DIM,
                (false, true) => SPATIAL_OBS_DIM,
                (true, false) => 15,
                (false, false) => 18,
            };
            assert_eq!(n, expected);
            let mut obs = vec![0.0; n];
            let mut rng = ChaCha8Rng::seed_from_u64(9);
            let mut pending_seen = 0.0f32;
            for ep in 0..4 {
                arm.reset(ep, &mut obs);
                for _ in 0..100 {
                    let t = match mode {
                        ActionMode::Discrete => {
                            let a: [u32; 3] =
                                std::array::from_fn(|_| rand::Rng::random_range(&mut rng, 0..3));
                            arm.step(ActionRef::Discrete(&a), &mut obs)
                        }
                        ActionMode::Continuous => {
                            // Samples far outside [-1, 1]: the env clips them.
                            let a: [f32; 3] = std::array::from_fn(|_| {
                                rand::Rng::random_range(&mut rng, -5.0..5.0)
                            });
                            arm.step(ActionRef::Continuous(&a), &mut obs)
                        }
                    };
                    let differences = obs_index::delta(dims)..obs_index::delta(dims) + dims;
                    let settle =
                        obs_index::settle_delta(dims)..obs_index::settle_delta(dims) + dims;
                    for (i, v) in obs.iter().enumerate() {
                        let wide = differences.contains(&i) || (observe && settle.contains(&i));
                        let bound = if wide { 2.0 } else { 1.0 };
                        assert!(v.is_finite() && v.abs() <= bound, "obs[{i}] = {v}");
                    }
                    let (s, tg, jt) = (arm.state(), arm.target(), arm.joint_targets());
                    for i in 0..NUM_JOINTS {
                        assert_eq!(obs[obs_index::COS + i], s.q[i].cos());
                        assert_eq!(obs[obs_index::SIN + i], s.q[i].sin());
                    }
                    for k in 0..dims {
                        let (e, g) = (obs[obs_index::EE + k], obs[obs_index::target(dims) + k]);
                        assert!((e - s.ee[k] / reach).abs() < 1e-6);
                        assert!((g - tg[k] / reach).abs() < 1e-6);
                        assert_eq!(obs[obs_index::delta(dims) + k], g - e);
                    }
                    if observe {
                        let fk = forward_kinematics(cfg.planar, &cfg.link_lengths, &jt);
                        for k in 0..dims {
                            let want = (tg[k] - fk[k]) / reach;
                            assert!((obs[obs_index::settle_delta(dims) + k] - want).abs() < 1e-5);
                        }
                        for i in 0..NUM_JOINTS {
                            let p = obs[obs_index::pending(dims) + i];
                            let want =
                                ((jt[i] - s.q[i]) / (2.0 * cfg.action_step)).clamp(-1.0, 1.0);
                            assert!((p - want).abs() < 1e-5, "pending[{i}] {p} vs {want}");
                            pending_seen = pending_seen.max(p.abs());
                        }
                    }
                    if t.terminated || t.truncated {
                        break;
                    }
                }
            }
            if observe {
                assert!(
                    pending_seen > 0.1,
                    "the pending motion never showed ({pending_seen})"
                );
            }
        }
    }
}

#[test]
fn continuous_actions_are_clipped_to_one_action_step() {
    let cfg = ArmConfig {
        action_mode: ActionMode::Continuous,
        ..ArmConfig::default()
    };
    let mut arm = env(cfg.clone());
    let mut obs = [0.0; OBS_DIM];
    arm.reset(1, &mut obs);
    let t0 = arm.joint_targets();
    arm.step(ActionRef::Continuous(&[10.0, -0.5, f32::NAN]), &mut obs);
    let t1 = arm.joint_targets();
    assert_eq!(t1[0], t0[0] + cfg.action_step);
    assert_eq!(t1[1], t0[1] - 0.5 * cfg.action_step);
    assert_eq!(t1[2], t0[2]);
    assert_eq!(arm.spec().action, ActionSpace::Continuous(3));
}

#[test]
fn targets_are_reachable_and_away_from_the_base_and_the_start() {
    for cfg in both_layouts() {
        let reach = cfg.reach();
        let mut arm = env(cfg.clone());
        let mut obs = vec![0.0; cfg.obs_dim()];
        let mut spread = (f32::MAX, f32::MIN);
        for seed in 0..300 {
            arm.reset(seed, &mut obs);
            let t = arm.target();
            let r = distance(t, [0.0; 3]);
            assert!(
                r <= reach && r >= cfg.min_target_fraction * reach,
                "seed {seed}: |t| = {r}"
            );
            assert!(arm.distance() >= cfg.min_target_start_distance);
            spread = (spread.0.min(t[0]), spread.1.max(t[0]));
        }
        // The targets cover the workspace, not one spot.
        assert!(spread.1 - spread.0 > reach, "targets span only {spread:?}");
        // Reachable: an independent random-search IK over angles inside the limits finds a
        // pose whose end effector is within the success radius of each target.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for seed in 0..20 {
            arm.reset(seed, &mut obs);
            let goal = arm.target();
            let mut best = f32::MAX;
            for _ in 0..20_000 {
                let q: [f32; 3] = std::array::from_fn(|i| {
                    let [lo, hi] = cfg.joint_limits[i];
                    rand::Rng::random_range(&mut rng, lo..=hi)
                });
                let p = forward_kinematics(cfg.planar, &cfg.link_lengths, &q);
                best = best.min(distance(p, goal));
            }
            assert!(
                best < cfg.target_radius,
                "seed {seed}: nearest pose {best} m away"
            );
        }
    }
}

fn rule(mode: RewardMode) -> RewardRule {
    RewardRule {
        mode,
        target_radius: 0.05,
        dead_band: 0.001,
        success_reward: 10.0,
        action_cost: 0.1,
        reach: 1.0,
        max_steps: 5,
    }
}

#[test]
fn paper_reward_signs_and_dead_band() {
    assert_eq!(paper_reward(0.5, 0.4, 0.001), 1.0);
    assert_eq!(paper_reward(0.4, 0.5, 0.001), -1.0);
    assert_eq!(paper_reward(0.5, 0.5005, 0.001), 0.0);
    assert_eq!(paper_reward(0.5, 0.4995, 0.001), 0.0);
    assert!(paper_failed(&[-1.0, -1.0, 0.0]));
    assert!(paper_failed(&[-1.0, -1.0, -1.0]));
    assert!(!paper_failed(&[-1.0, -1.0, 1.0]));
    assert!(!paper_failed(&[-1.0, 0.0, 0.0]));
}

fn run(rule: &RewardRule, start: f32, dists: &[f32]) -> Vec<Transition> {
    let mut tally = Tally::new(start);
    dists
        .iter()
        .map(|&d| score_step(rule, &mut tally, d, 0.0))
        .collect()
}

#[test]
fn paper_termination_on_three_bad_steps_success_and_cap() {
    let r = rule(RewardMode::Paper);
    // Farther, farther: two -1 already sum below -1 (the window starts with zeros).
    let t = run(&r, 0.5, &[0.6, 0.7]);
    assert_eq!(t[0].reward, -1.0);
    assert!(!t[0].terminated);
    assert!(t[1].terminated && !t[1].truncated && !t[1].success);
    // Farther, closer, farther, farther: the window [+1, -1, -1] sums to -1, not below;
    // the next farther step makes [-1, -1, -1].
    let t = run(&r, 0.5, &[0.6, 0.55, 0.6, 0.65, 0.7]);
    assert!(t[..4].iter().all(|x| !x.terminated), "{t:?}");
    assert!(t[4].terminated);
    // Closing in: success terminates and earns success_reward (not the +1 of the approach).
    let t = run(&r, 0.2, &[0.15, 0.1, 0.04]);
    assert!(t[2].terminated && t[2].success && t[2].reward == 10.0);
    assert!(t[0].reward == 1.0 && t[1].reward == 1.0);
    assert!(t[..2].iter().all(|x| !x.terminated && !x.success));
    // Even a success reached by drifting back into the radius is worth success_reward.
    let t = run(&r, 0.045, &[0.049]);
    assert!(t[0].success && t[0].reward == 10.0);
    // Standing still (0 rewards) for the step cap truncates.
    let t = run(&r, 0.3, &[0.3; 5]);
    assert!(t[..4].iter().all(|x| !x.terminated && !x.truncated));
    assert!(t[4].truncated && !t[4].terminated && t[4].reward == 0.0);
    // Success on the capped step is a termination, not a truncation.
    let t = run(&r, 0.3, &[0.3, 0.3, 0.3, 0.3, 0.01]);
    assert!(t[4].terminated && !t[4].truncated && t[4].success);
}

#[test]
fn dense_reward_is_distance_and_action_cost_and_never_fails() {
    let r = rule(RewardMode::Dense);
    let mut tally = Tally::new(0.5);
    let t = score_step(&r, &mut tally, 0.6, 2.0);
    assert!((t.reward - (-0.6 - 0.1 * 2.0)).abs() < 1e-6);
    // Moving away does not terminate in dense mode.
    let t = run(&r, 0.5, &[0.6, 0.7, 0.8, 0.9]);
    assert!(t.iter().all(|x| !x.terminated));
    let t = run(&r, 0.5, &[0.6, 0.7, 0.8, 0.9, 0.95]);
    assert!(t[4].truncated);
    let t = run(&r, 0.5, &[0.03]);
    assert!(t[0].terminated && t[0].success);
}

#[test]
fn env_step_reports_the_paper_reward_of_its_distance_change() {
    let cfg = ArmConfig::default();
    let mut arm = env(cfg.clone());
    let mut obs = [0.0; OBS_DIM];
    let (mut successes, mut signs) = (0, [0; 3]);
    for seed in 0..6 {
        arm.reset(seed, &mut obs);
        let mut prev = arm.distance();
        // Random steps first (+1, 0 and -1 all occur), then greedy ones to the target.
        let random = pseudo_actions(seed, 4);
        for step in 0.. {
            let a = random
                .get(step)
                .copied()
                .unwrap_or_else(|| arm.greedy_action());
            let t = arm.step(ActionRef::Discrete(&a), &mut obs);
            let d = arm.distance();
            assert_eq!(t.success, d <= cfg.target_radius);
            if t.success {
                assert_eq!(t.reward, cfg.success_reward);
                successes += 1;
            } else {
                let r = paper_reward(prev, d, cfg.dead_band);
                assert_eq!(t.reward, r);
                signs[(r + 1.0) as usize] += 1;
            }
            prev = d;
            if t.terminated || t.truncated {
                break;
            }
        }
    }
    assert!(
        successes > 0 && signs[0] > 0 && signs[2] > 0,
        "{successes} {signs:?}"
    );
}

/// Runs the greedy controller for `episodes` seeds; returns the successes and the
/// median steps to success.
fn greedy_run(cfg: &ArmConfig, episodes: u64) -> (u64, u32) {
    let mut arm = env(cfg.clone());
    let mut obs = vec![0.0; cfg.obs_dim()];
    let (mut successes, mut steps_to_success) = (0, Vec::new());
    for seed in 0..episodes {
        arm.reset(10_000 + seed, &mut obs);
        loop {
            let a = arm.greedy_action();
            let t = arm.step(ActionRef::Discrete(&a), &mut obs);
            if t.success {
                successes += 1;
                steps_to_success.push(arm.steps());
            }
            if t.terminated || t.truncated {
                break;
            }
        }
    }
    steps_to_success.sort_unstable();
    let median = steps_to_success
        .get(steps_to_success.len() / 2)
        .copied()
        .unwrap_or(0);
    (successes, median)
}

#[test]
fn a_greedy_controller_solves_the_default_task() {
    for cfg in both_layouts() {
        let (successes, median) = greedy_run(&cfg, 100);
        println!(
            "greedy (planar {}): {successes}/100 successes, median {median} steps",
            cfg.planar
        );
        // Measured (planar): 100 % over 500 seeds, median 12 steps; the task must be solvable
        // by a greedy controller at >= 90 %.
        assert!(successes >= 95, "only {successes}/100 reached the target");
        assert!(median <= 30, "median steps to success {median}");
    }
}

#[test]
fn config_validation_names_the_bad_field() {
    assert_eq!(ArmConfig::default().validate(), Ok(()));
    let cases: Vec<(ArmConfig, &str)> = vec![
        (
            ArmConfig {
                link_lengths: [0.4, -0.1, 0.2],
                ..ArmConfig::default()
            },
            "link_lengths[1]",
        ),
        (
            ArmConfig {
                link_masses: [1.0, 1.0, f32::NAN],
                ..ArmConfig::default()
            },
            "link_masses[2]",
        ),
        (
            ArmConfig {
                joint_limits: [[1.0, -1.0], [-1.0, 1.0], [-1.0, 1.0]],
                ..ArmConfig::default()
            },
            "joint_limits[0]",
        ),
        (
            ArmConfig {
                home_angles: [0.0, 3.0, 0.0],
                ..ArmConfig::default()
            },
            "home_angles[1]",
        ),
        (
            ArmConfig {
                dt: 0.0,
                ..ArmConfig::default()
            },
            "dt",
        ),
        (
            ArmConfig {
                substeps: 0,
                ..ArmConfig::default()
            },
            "substeps",
        ),
        (
            ArmConfig {
                target_radius: 0.9,
                ..ArmConfig::default()
            },
            "target_radius",
        ),
        (
            ArmConfig {
                max_steps: 0,
                ..ArmConfig::default()
            },
            "max_steps",
        ),
        (
            ArmConfig {
                action_step: -0.1,
                ..ArmConfig::default()
            },
            "action_step",
        ),
    ];
    for (cfg, field) in cases {
        match cfg.validate() {
            Err(RlError::Config { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: expected a config error, got {other:?}"),
        }
        assert!(ArmEnv::new(cfg).is_err());
    }
}

#[test]
fn config_parses_with_defaults_and_rejects_unknown_fields() {
    let cfg: ArmConfig = serde_json::from_str(
        r#"{"action_mode": "continuous", "reward_mode": "dense", "max_steps": 99}"#,
    )
    .unwrap();
    assert_eq!(cfg.action_mode, ActionMode::Continuous);
    assert_eq!(cfg.reward_mode, RewardMode::Dense);
    assert_eq!(cfg.max_steps, 99);
    assert_eq!(cfg.link_lengths, ArmConfig::default().link_lengths);
    assert!(serde_json::from_str::<ArmConfig>(r#"{"max_step": 99}"#).is_err());
    let round: ArmConfig = serde_json::from_str(&serde_json::to_string(&cfg).unwrap()).unwrap();
    assert_eq!(round, cfg);
}

#[test]
fn overrides_accept_physical_parameters_within_their_band() {
    let genesis = ArmConfig::default();
    let local = genesis
        .with_overrides(&[
            ("link_masses", "1.2,0.7,0.45"),
            ("link_lengths.2", "0.26"),
            ("motor_stiffness", "36000"),
        ])
        .unwrap();
    assert_eq!(local.link_masses, [1.2, 0.7, 0.45]);
    assert_eq!(local.link_lengths, [0.4, 0.35, 0.26]);
    assert_eq!(local.motor_stiffness, 36000.0);
    assert_eq!(
        genesis,
        ArmConfig::default(),
        "the genesis config is untouched"
    );
    let mut c = genesis;
    c.apply_override("motor_damping", "250").unwrap();
    assert_eq!(c.motor_damping, 250.0);
    // The overridden arm still runs.
    let mut arm = env(local);
    let mut obs = [0.0; OBS_DIM];
    arm.reset(0, &mut obs);
    arm.step(ActionRef::Discrete(&[2, 0, 1]), &mut obs);
    assert!(obs.iter().all(|v| v.is_finite()));
}

#[test]
fn overrides_reject_task_fields_out_of_band_values_and_junk() {
    let genesis = ArmConfig::default();
    let refused = |k: &str, v: &str| match genesis.with_overrides(&[(k, v)]) {
        Err(RlError::Override { key, problem }) => {
            assert_eq!(key, k);
            problem
        }
        other => panic!("{k}={v}: expected an override error, got {other:?}"),
    };
    for k in [
        "action_mode",
        "reward_mode",
        "max_steps",
        "target_radius",
        "dt",
        "gravity",
    ] {
        assert!(refused(k, "1").contains("defines the task"), "{k}");
    }
    assert!(refused("link_lengths.0", "0.5").contains("outside the allowed band"));
    assert!(refused("link_masses", "1,1").contains("expected 3"));
    assert!(refused("link_masses.3", "1").contains("out of range"));
    assert!(refused("motor_stiffness", "abc").contains("not a number"));
    assert!(refused("motor_stiffness", "NaN").contains("outside"));
    assert!(refused("colour", "red").contains("not a local override"));
    // A refused override changes nothing, even when its first value was fine.
    let mut c = genesis.clone();
    assert!(c.apply_override("link_masses", "1.1,9,0.4").is_err());
    assert_eq!(c, genesis);
    // Repeating a key cannot walk a value out of its band: each is checked against genesis.
    assert!(
        genesis
            .with_overrides(&[("link_lengths.0", "0.418"), ("link_lengths.0", "0.436")])
            .is_err()
    );
}

#[test]
fn pixel_observations_hold_this_arm_the_last_arm_and_the_target() {
    let cfg = ArmConfig {
        pixels: 32,
        ..ArmConfig::default()
    };
    let mut arm = env(cfg.clone());
    let spec = arm.spec();
    assert_eq!(spec.obs_dim, 32 * 32 * 3);
    assert_eq!(cfg.image().map(|i| i.len()), Some(spec.obs_dim));
    let mut obs = vec![-1.0; spec.obs_dim];
    arm.reset(5, &mut obs);
    let channel =
        |obs: &[f32], c: usize| obs.iter().skip(c).step_by(3).copied().collect::<Vec<_>>();
    // After a reset both arm channels are the same image; the target is lit in its own.
    let first = channel(&obs, 0);
    let target = channel(&obs, 2);
    assert_eq!(first, channel(&obs, 1));
    assert!(first.contains(&1.0) && target.contains(&1.0));
    assert!(obs.iter().all(|v| (0.0..=1.0).contains(v)));
    // A step moves the arm: the new image differs, the old one moved to channel 1, and the
    // target stays where it was.
    let mut moved = false;
    for _ in 0..5 {
        let before = channel(&obs, 0);
        if arm
            .step(ActionRef::Discrete(&[2, 2, 2]), &mut obs)
            .terminated
        {
            break;
        }
        assert_eq!(channel(&obs, 1), before);
        assert_eq!(channel(&obs, 2), target);
        moved |= channel(&obs, 0) != before;
    }
    assert!(moved, "turning every joint must change the image");
    // The same seed gives the same pixels; the rendering is deterministic.
    let mut again = vec![0.0; spec.obs_dim];
    arm.reset(5, &mut again);
    assert_eq!(channel(&again, 0), first);
}

#[test]
fn pixel_config_is_checked() {
    for (pixels, planar) in [(8, true), (200, true), (32, false)] {
        let cfg = ArmConfig {
            pixels,
            planar,
            ..ArmConfig::default()
        };
        assert!(
            matches!(cfg.validate(), Err(RlError::Config { ref field, .. }) if field == "pixels"),
            "pixels {pixels} planar {planar}"
        );
    }
    // The field is omitted from JSON when off, so state genesis files keep their bytes.
    let json = serde_json::to_string(&ArmConfig::default()).unwrap();
    assert!(!json.contains("pixels"));
}
