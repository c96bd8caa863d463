//! The world model: true positions Q_k, the robots' kinematics with the `[world]`
//! perturbations, sensing, and the elastic object they carry. One implementation, stepped by
//! the centralized simulator's closed form and by the world node alike (rapier's
//! `PhysicsPipeline::step` is the model: every input in the signature).

use mission::law::Vec3;
use mission::rng::{stream, Rng};
use mission::unicycle::Unicycle;
use mission::Mission;
use serde::{Deserialize, Serialize};

use crate::contact::{ContactState, Contacts};
use crate::object::ElasticObject;
use crate::physics::Physics;

/// The world's command watchdog (s): `Mission::watchdog_s`, ∞ for a simulated ROS 2 fleet that
/// keeps its last command, as a TurtleBot 3 does: the agents' dead man's switch is what stops a
/// robot whose agent died.
pub fn watchdog_s(mission: &Mission) -> f64 {
    mission.watchdog_s().unwrap_or(f64::INFINITY)
}

/// Why a checkpointed state does not fit a mission.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct Mismatch(pub String);

/// True positions and everything that moves them.
#[derive(Clone, Debug)]
pub struct World {
    physics: Physics,
    motion_rng: Rng,
    q: Vec<Vec3>,
    /// Control tick k: `q` is the sample Q_k.
    k: u64,
    dt: f64,
    /// Physics steps per control tick.
    substeps: u32,
    /// Motion and sensing are exact: Q_{k+1} = Q_k + dt · U is computed as written.
    exact: bool,
    /// The mission's elastic object, stepped after the robots every tick (its grasped
    /// particles follow their robots).
    object: Option<ElasticObject>,
    /// Differential-drive robots (`kinematics = "unicycle"`): `q` holds their look-ahead
    /// points, `headings` their θ_i.
    unicycle: Option<Unicycle>,
    headings: Vec<f64>,
    /// Contact between the bodies, measured at every physics step (robots with `[safety]`
    /// bodies only).
    contacts: Option<Contacts>,
}

/// The world's state in a checkpoint (per-robot parameters follow from the seed).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldState {
    pub k: u64,
    pub q: Vec<[f64; 3]>,
    pub motion_rng: Rng,
    /// The elastic object's particle positions and velocities, if the mission has one.
    #[serde(default)]
    pub object: Option<ObjectState>,
    /// The unicycles' headings (rad), if the robots are unicycles.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub headings: Vec<f64>,
    /// The contact measurement, if the robots have bodies.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact: Option<ContactState>,
}

/// The elastic object's state in a checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectState {
    /// Particle positions.
    pub x: Vec<[f64; 3]>,
    /// Particle velocities.
    pub v: Vec<[f64; 3]>,
}

impl World {
    /// The world at Q(0) = the mission's start, per-robot parameters drawn from the seed.
    pub fn new(mission: &Mission) -> World {
        let w = &mission.world;
        let mut params_rng = Rng::stream(w.seed, stream::PARAMS);
        let physics = Physics::new(w, mission.dim, mission.n(), &mut params_rng);
        let substeps = match w.physics_hz {
            Some(hz) => ((hz / mission.rate_hz).round() as u32).max(1),
            None => 1,
        };
        let mut contacts = Contacts::new(mission);
        if let Some(c) = contacts.as_mut() {
            c.measure(&mission.start, &mission.start_headings);
        }
        World {
            contacts,
            physics,
            motion_rng: Rng::stream(w.seed, stream::MOTION),
            q: mission.start.clone(),
            k: 0,
            dt: mission.dt(),
            substeps,
            exact: substeps == 1 && w.is_physically_ideal() && w.unicycle.is_none(),
            object: mission.object.as_ref().map(|o| ElasticObject::from_spec(o, &mission.start)),
            unicycle: w.unicycle,
            headings: mission.start_headings.clone(),
        }
    }

    /// The unicycles' headings θ_i (rad); empty for holonomic robots.
    pub fn headings(&self) -> &[f64] {
        &self.headings
    }

    /// The contact measurement (robots with bodies only).
    pub fn contacts(&self) -> Option<&Contacts> {
        self.contacts.as_ref()
    }

    pub fn contacts_mut(&mut self) -> Option<&mut Contacts> {
        self.contacts.as_mut()
    }

    fn measure(&mut self) {
        if let Some(c) = self.contacts.as_mut() {
            c.measure(&self.q, &self.headings);
        }
    }

    /// A recorder's contact measurement: a robot never observed (`unseen[i]`) is nowhere, so
    /// no contact is measured with it (its NaN centre's gaps are neither < 0 nor a minimum).
    fn measure_seen(&mut self, unseen: &[bool]) {
        let Some(c) = self.contacts.as_mut() else { return };
        if !unseen.contains(&true) {
            return c.measure(&self.q, &self.headings);
        }
        let q: Vec<Vec3> =
            self.q.iter().zip(unseen).map(|(p, &u)| if u { Vec3::repeat(f64::NAN) } else { *p }).collect();
        c.measure(&q, &self.headings);
    }

    /// True positions Q_k.
    pub fn positions(&self) -> &[Vec3] {
        &self.q
    }

    /// Overwrites the true positions (experiments that script the robots, e.g. bending a bar).
    pub fn set_positions(&mut self, q: &[Vec3]) {
        self.q.copy_from_slice(q);
    }

    /// The control tick k.
    pub fn k(&self) -> u64 {
        self.k
    }

    /// Simulated time t = k · dt.
    pub fn time(&self) -> f64 {
        self.k as f64 * self.dt
    }

    pub fn physics(&self) -> &Physics {
        &self.physics
    }

    /// Physics steps per control tick.
    pub fn substeps(&self) -> u32 {
        self.substeps
    }

    /// The elastic object, if there is one.
    pub fn object(&self) -> Option<&ElasticObject> {
        self.object.as_ref()
    }

    /// Replaces (or removes) the elastic object, e.g. one built by an experiment.
    pub fn set_object(&mut self, object: Option<ElasticObject>) {
        self.object = object;
    }

    /// Robot i's sensed position: the true one through the sensing noise.
    pub fn sense(&mut self, i: usize) -> Vec3 {
        self.physics.sense(self.q[i], &mut self.motion_rng)
    }

    /// Integrates one control tick with the commands `u` held (zero-order hold) and advances k.
    ///
    /// Exact world: `Q_{k+1} = Q_k + dt · U`, the paper's sampled-data system. Otherwise
    /// q̇_i = physics_i(u_i) (gain, saturation, dead zone, direction error, noise) integrated
    /// in `substeps` equal Euler steps. The object moves after the robots: its grasped
    /// particles take the robots' new positions, the free ones follow by shape matching.
    pub fn step(&mut self, u: &[Vec3]) {
        if self.exact {
            for (q, ui) in self.q.iter_mut().zip(u) {
                *q += *ui * self.dt;
            }
            self.measure();
        } else if let Some(uni) = self.unicycle {
            // The perturbed point velocity, through the unicycle: v and ω held over each
            // physics step (issue 22; `mission::unicycle`).
            let h = self.dt / self.substeps as f64;
            for _ in 0..self.substeps {
                for (i, ((q, th), ui)) in self.q.iter_mut().zip(self.headings.iter_mut()).zip(u).enumerate() {
                    let wanted = self.physics.velocity(i, *ui, &mut self.motion_rng);
                    (*q, *th) = uni.step(*q, *th, uni.command(wanted, *th), h);
                }
                self.measure();
            }
        } else {
            let h = self.dt / self.substeps as f64;
            for _ in 0..self.substeps {
                for (i, (q, ui)) in self.q.iter_mut().zip(u).enumerate() {
                    *q += self.physics.velocity(i, *ui, &mut self.motion_rng) * h;
                }
                self.measure();
            }
        }
        if let Some(obj) = self.object.as_mut() {
            obj.step(&self.q, self.dt);
        }
        self.k += 1;
    }

    /// A recorder's world (`WorldConfig::observed`): robot `i` was seen at `p` (a unicycle's
    /// look-ahead point) with heading `heading`.
    pub fn observe(&mut self, i: usize, p: Vec3, heading: f64) {
        self.q[i] = p;
        if let Some(h) = self.headings.get_mut(i) {
            *h = heading;
        }
    }

    /// A recorder's tick: time advances, the robots are where they were last observed (and
    /// their contact is measured there, at the tick rate of the observations); a robot never
    /// observed (`unseen[i]`, issue 33) is nowhere.
    pub fn advance(&mut self, unseen: &[bool]) {
        self.measure_seen(unseen);
        self.k += 1;
    }

    /// The state a checkpoint keeps.
    pub fn state(&self) -> WorldState {
        WorldState {
            k: self.k,
            q: self.q.iter().map(|p| mission::wire::to_wire(*p)).collect(),
            motion_rng: self.motion_rng.clone(),
            object: self.object.as_ref().map(|o| ObjectState {
                x: o.positions().iter().map(|p| mission::wire::to_wire(*p)).collect(),
                v: o.velocities().iter().map(|p| mission::wire::to_wire(*p)).collect(),
            }),
            headings: self.headings.clone(),
            contact: self.contacts.as_ref().map(Contacts::state),
        }
    }

    /// Continues from a checkpoint's state; the caller checked it against the mission.
    pub fn restore(&mut self, s: &WorldState) {
        self.k = s.k;
        self.q = s.q.iter().map(|p| mission::wire::from_wire(*p)).collect();
        self.motion_rng = s.motion_rng.clone();
        self.headings = s.headings.clone();
        if let (Some(c), Some(cs)) = (self.contacts.as_mut(), &s.contact) {
            c.restore(cs);
        }
        if let (Some(obj), Some(ObjectState { x, v })) = (self.object.as_mut(), &s.object) {
            let x: Vec<Vec3> = x.iter().map(|p| mission::wire::from_wire(*p)).collect();
            let v: Vec<Vec3> = v.iter().map(|p| mission::wire::from_wire(*p)).collect();
            obj.set_state(&x, &v);
        }
    }

    /// Whether a checkpointed state fits this world (robot and particle counts, finite).
    pub fn check(&self, s: &WorldState) -> Result<(), Mismatch> {
        let no = |m: String| Err(Mismatch(m));
        if s.q.len() != self.q.len() {
            return no(format!("it has {} robots, the mission {}", s.q.len(), self.q.len()));
        }
        if s.q.iter().flatten().any(|x| !x.is_finite()) {
            return no("it holds a non-finite position".into());
        }
        if s.headings.len() != self.headings.len() || s.headings.iter().any(|x| !x.is_finite()) {
            return no(format!(
                "it has {} headings, the mission's unicycles {}",
                s.headings.len(),
                self.headings.len()
            ));
        }
        match (&self.object, &s.object) {
            (Some(obj), Some(o)) if o.x.len() != obj.positions().len() || o.v.len() != o.x.len() => {
                no("its object does not match the mission's".into())
            }
            (Some(_), Some(o)) if o.x.iter().chain(&o.v).flatten().any(|x| !x.is_finite()) => {
                no("its object holds a non-finite number".into())
            }
            _ => Ok(()),
        }
    }
}
