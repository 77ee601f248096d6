//! The rapier side of the arm: a fixed base and three rod links joined by revolute
//! multibody joints with limits and position motors.
//!
//! Only what the arm needs is built: no colliders (so broad and narrow phase have nothing
//! to do), bodies that never sleep (a sleeping arm would ignore new motor targets).
//! `rebuild` makes a fresh world for each episode, so an episode depends only on its start
//! angles, never on what ran before on the same instance; the pipeline, whose state is
//! workspace only, is kept.

use rapier3d::prelude::*;

use super::config::{ArmConfig, NUM_JOINTS};

/// The physics world of one arm.
pub(crate) struct ArmSim {
    gravity: Vector,
    params: IntegrationParameters,
    substeps: u32,
    stiffness: f32,
    damping: f32,
    tip_length: f32,
    pipeline: PhysicsPipeline,
    islands: IslandManager,
    broad_phase: DefaultBroadPhase,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
    /// The handle of each joint (the handle of its child link's body).
    joints: [MultibodyJointHandle; NUM_JOINTS],
}

impl std::fmt::Debug for ArmSim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ArmSim")
            .field("dt", &self.params.dt)
            .field("substeps", &self.substeps)
            .finish_non_exhaustive()
    }
}

/// The rapier index of a revolute joint's free coordinate: it rotates about its local x.
const REVOLUTE_COORD: usize = JointAxis::AngX as usize;

impl ArmSim {
    /// Builds the arm of a validated config at joint angles `q0`, at rest.
    pub(crate) fn new(cfg: &ArmConfig, q0: &[f32; NUM_JOINTS]) -> Self {
        let params = IntegrationParameters {
            dt: cfg.dt,
            num_solver_iterations: cfg.solver_iterations as usize,
            ..IntegrationParameters::default()
        };
        let mut pipeline = PhysicsPipeline::new();
        pipeline.counters.disable();
        let mut sim = Self {
            gravity: if cfg.gravity {
                Vector::new(0.0, -9.81, 0.0)
            } else {
                Vector::ZERO
            },
            params,
            substeps: cfg.substeps,
            stiffness: cfg.motor_stiffness,
            damping: cfg.motor_damping,
            tip_length: cfg.link_lengths[NUM_JOINTS - 1],
            pipeline,
            islands: IslandManager::new(),
            broad_phase: DefaultBroadPhase::new(),
            narrow_phase: NarrowPhase::new(),
            bodies: RigidBodySet::new(),
            colliders: ColliderSet::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints: MultibodyJointSet::new(),
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
            joints: [MultibodyJointHandle::invalid(); NUM_JOINTS],
        };
        sim.rebuild(cfg, q0);
        sim
    }

    /// Replaces the world by a fresh arm at joint angles `q0`, at rest, with the motor
    /// targets at `q0`.
    pub(crate) fn rebuild(&mut self, cfg: &ArmConfig, q0: &[f32; NUM_JOINTS]) {
        self.islands = IslandManager::new();
        self.broad_phase = DefaultBroadPhase::new();
        self.narrow_phase = NarrowPhase::new();
        self.bodies = RigidBodySet::new();
        self.colliders = ColliderSet::new();
        self.impulse_joints = ImpulseJointSet::new();
        self.multibody_joints = MultibodyJointSet::new();
        self.soft_bodies = SoftBodySet::new();
        self.ccd = CCDSolver::new();

        let mut parent = self.bodies.insert(RigidBodyBuilder::fixed());
        // Where the next joint sits in the parent's frame: the parent rod's tip.
        let mut anchor = Vector::ZERO;
        for (i, &q) in q0.iter().enumerate() {
            let (len, mass) = (cfg.link_lengths[i], cfg.link_masses[i]);
            let r = cfg.link_radius;
            // The spatial arm's first link is a column along +y yawing about +y; every
            // other link is a rod along its local +x turning about +z.
            let (axis, along) = if !cfg.planar && i == 0 {
                (Vector::Y, Vector::Y)
            } else {
                (Vector::Z, Vector::X)
            };
            // A uniform rod from the joint (the body origin) to the tip.
            let across = mass * (len * len / 12.0 + r * r / 4.0);
            let inertia = Vector::splat(across) - along * (across - 0.5 * mass * r * r);
            let mprops = MassProperties::new(along * (0.5 * len), mass, inertia);
            let link = self.bodies.insert(
                RigidBodyBuilder::dynamic()
                    .additional_mass_properties(mprops)
                    .can_sleep(false),
            );
            let [lo, hi] = cfg.joint_limits[i];
            let joint = RevoluteJointBuilder::new(axis)
                .local_anchor1(anchor)
                .local_anchor2(Vector::ZERO)
                .limits([lo, hi])
                .motor_model(MotorModel::AccelerationBased)
                .motor_position(q, cfg.motor_stiffness, cfg.motor_damping)
                .motor_max_force(cfg.motor_max_force);
            // Insertion only fails for a cycle or a second parent, which this chain cannot
            // form; keep the invalid handle rather than panic (the state reads then return
            // zeros and the tests catch it).
            if let Some(h) = self.multibody_joints.insert(parent, link, joint, true) {
                self.joints[i] = h;
            }
            parent = link;
            anchor = along * len;
        }

        // Settle the root (a fixed base collapses from a free joint to 0 dofs), then move
        // the joints from 0 to q0: adding to exact zeros keeps q0 bit for bit.
        if let Some((mb, _)) = self.multibody_joints.get_mut(self.joints[0]) {
            mb.forward_kinematics(&self.bodies, true);
            mb.apply_displacements(q0);
            mb.forward_kinematics(&self.bodies, false);
            mb.update_rigid_bodies(&mut self.bodies, true);
        }
    }

    /// Sets every joint's motor target angle.
    pub(crate) fn set_targets(&mut self, targets: &[f32; NUM_JOINTS]) {
        for (h, &t) in self.joints.iter().zip(targets) {
            if let Some((mb, link)) = self.multibody_joints.get_mut_internal(*h)
                && let Some(link) = mb.link_mut(link)
            {
                link.joint.data.set_motor_position(
                    JointAxis::AngX,
                    t,
                    self.stiffness,
                    self.damping,
                );
            }
        }
    }

    /// Advances one env step: `substeps` physics steps.
    pub(crate) fn step(&mut self) {
        for _ in 0..self.substeps {
            self.pipeline.step(
                self.gravity,
                &self.params,
                &mut self.islands,
                &mut self.broad_phase,
                &mut self.narrow_phase,
                &mut self.bodies,
                &mut self.colliders,
                &mut self.impulse_joints,
                &mut self.multibody_joints,
                &mut self.soft_bodies,
                &mut self.ccd,
                &(),
                &(),
            );
        }
    }

    /// Joint angles, joint velocities and the end-effector position, read from the sim.
    pub(crate) fn read(&self) -> ([f32; NUM_JOINTS], [f32; NUM_JOINTS], [f32; 3]) {
        let mut q = [0.0; NUM_JOINTS];
        let mut qd = [0.0; NUM_JOINTS];
        let mut ee = [0.0; 3];
        for (i, h) in self.joints.iter().enumerate() {
            if let Some((mb, id)) = self.multibody_joints.get(*h)
                && let Some(link) = mb.link(id)
            {
                q[i] = link.joint.coords()[REVOLUTE_COORD];
                qd[i] = mb.joint_velocity(link).get(0).copied().unwrap_or(0.0);
                if i == NUM_JOINTS - 1 {
                    let tip = link.local_to_world().transform_point(Vector::new(
                        self.tip_length,
                        0.0,
                        0.0,
                    ));
                    ee = [tip.x, tip.y, tip.z];
                }
            }
        }
        (q, qd, ee)
    }
}
