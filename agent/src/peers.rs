//! What an agent holds of its peers: each peer's latest pose (issue 35).
//!
//! A process's agent takes its peers' poses one by one, each into its own slot. In the
//! simulator's in-process team a thousand agents hear the same thousand poses at one instant;
//! copying each into every receiver's own table was 10⁶ stores of ~100 B a tick, 100 MB written
//! per tick to memory no cache holds, and most of the run's time (BENCHMARKS.md, issue 35).
//! So the team hands every receiver one shared [`PoseBatch`] of the instant, and a receiver
//! whose link emulates nothing takes a pose in by pointing at its row: [`Peers`] keeps, per
//! peer, either its own entry or the index of a shared batch it holds. What the agent reads back
//! ([`Peers::get`], [`Peers::heard`]) is the same either way, so the controller cannot tell how
//! a pose came.
//!
//! [`FullTeam`] is the same idea for the formation: every agent of the whole team computes the
//! same C_b⁺ (48 kB at N = 1 000), so the team's agents share one.

use std::sync::{Arc, OnceLock};

use mission::law::{Formation, Vec3};
use mission::Mission;

/// A peer's pose as it broadcast it: its sensing of tick `tick` of world epoch `epoch` (with
/// `predict = "full"` predicted `ahead` ticks on), and `vel`, the command it sent last.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub epoch: u64,
    pub tick: u64,
    pub pos: Vec3,
    pub vel: Vec3,
    pub ahead: u32,
}

/// A pose as an agent holds it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Entry {
    pub epoch: u64,
    /// `None`: kept from an earlier epoch of the world (its position is still the peer's
    /// latest, its tick compares with nothing, so any pose of the current epoch replaces it).
    pub tick: Option<u64>,
    pub pos: Vec3,
    /// The peer's command when it broadcast, and how many ticks ahead of `tick` its position
    /// was predicted (for the prediction).
    pub vel: Vec3,
    pub ahead: u32,
    /// When we received it (driver time, s).
    pub at: f64,
}

impl Entry {
    pub fn of(p: &Pose, at: f64) -> Entry {
        Entry { epoch: p.epoch, tick: Some(p.tick), pos: p.pos, vel: p.vel, ahead: p.ahead, at }
    }
}

/// The poses broadcast at one instant, in the order they were sent, at most one per robot:
/// what an in-process network hands every receiver at once. Column by column, so that a
/// receiver's pass over the ticks (is each newer than what it holds?) or the positions (the
/// law's snapshot) reads 8 or 24 bytes a robot, not the whole pose.
#[derive(Clone, Debug)]
pub struct PoseBatch {
    /// has[j]: robot j's pose is in the batch (the other columns' row j is then its).
    has: Vec<bool>,
    epoch: Vec<u64>,
    tick: Vec<u64>,
    pos: Vec<Vec3>,
    vel: Vec<Vec3>,
    ahead: Vec<u32>,
    order: Vec<u32>,
    /// The (epoch, tick) of every pose so far, while they all share one.
    common: Option<(u64, u64)>,
    mixed: bool,
}

impl PoseBatch {
    /// An empty batch for a team of `n`.
    pub fn new(n: usize) -> PoseBatch {
        PoseBatch {
            has: vec![false; n],
            epoch: vec![0; n],
            tick: vec![0; n],
            pos: vec![Vec3::zeros(); n],
            vel: vec![Vec3::zeros(); n],
            ahead: vec![0; n],
            order: Vec::new(),
            common: None,
            mixed: false,
        }
    }

    /// Adds robot `id`'s pose; false (and nothing added) if the batch has one of it already
    /// or `id` is outside the team: the sender starts another batch.
    pub fn push(&mut self, id: u32, p: Pose) -> bool {
        let j = id as usize;
        if self.has.get(j) != Some(&false) {
            return false;
        }
        self.has[j] = true;
        (self.epoch[j], self.tick[j], self.pos[j], self.vel[j], self.ahead[j]) =
            (p.epoch, p.tick, p.pos, p.vel, p.ahead);
        self.order.push(id);
        self.mixed |= *self.common.get_or_insert((p.epoch, p.tick)) != (p.epoch, p.tick);
        true
    }

    /// The one (epoch, tick) of a batch that holds every robot's pose of it (a lockstep team's
    /// every tick), if it is one.
    #[inline]
    pub fn whole(&self) -> Option<(u64, u64)> {
        self.common.filter(|_| !self.mixed && self.order.len() == self.has.len())
    }

    /// The poses in the order they were sent.
    pub fn iter(&self) -> impl Iterator<Item = (u32, Pose)> + '_ {
        self.order.iter().map(|&id| (id, self.pose(id as usize)))
    }

    /// The robots whose poses these are, in the order they were sent.
    #[inline]
    pub fn ids(&self) -> &[u32] {
        &self.order
    }

    /// Robot j's pose's (epoch, tick) (j in the batch).
    #[inline]
    pub fn stamp(&self, j: usize) -> (u64, u64) {
        (self.epoch[j], self.tick[j])
    }

    pub fn len(&self) -> usize {
        self.order.len()
    }

    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// Whether robot `id`'s pose is in the batch.
    pub fn has(&self, id: u32) -> bool {
        self.has.get(id as usize).copied().unwrap_or(false)
    }

    /// Every robot's position, by id (a robot not in the batch: zero).
    #[inline]
    pub fn positions(&self) -> &[Vec3] {
        &self.pos
    }

    /// Robot j's pose (j in the batch).
    #[inline]
    pub fn pose(&self, j: usize) -> Pose {
        debug_assert!(self.has[j], "a peer points only at a batch that has its pose");
        Pose { epoch: self.epoch[j], tick: self.tick[j], pos: self.pos[j], vel: self.vel[j], ahead: self.ahead[j] }
    }
}

/// A shared batch this agent took poses from, received at `at`.
struct Layer {
    batch: Arc<PoseBatch>,
    at: f64,
}

/// How many batches an agent holds before it lets go of those no peer points at any more: a
/// team whose every robot broadcasts every tick needs two (the last and the one coming in).
const LAYERS: usize = 4;

/// Which shared batch a pose is taken from ([`Peers::open`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct LayerId(u32);

/// Each peer's latest pose, and when it arrived.
pub(crate) struct Peers {
    n: usize,
    /// src[j]: 0, the pose is own[j] (or there is none); s > 0, row j of layers[s − 1].
    src: Vec<u32>,
    /// The poses taken one by one (allocated at the first: an agent of the simulator's team
    /// whose links emulate nothing never has one).
    own: Vec<Option<Entry>>,
    /// heard[j]: when peer j's latest own-slot pose arrived (−∞ before any; allocated with
    /// `own`). A pose of a batch arrived when the batch did.
    heard: Vec<f64>,
    layers: Vec<Option<Layer>>,
    free: Vec<u32>,
    /// Every peer points at this layer, which holds every robot's pose ([`Peers::take_all`]).
    whole: Option<LayerId>,
}

impl Peers {
    pub fn new(n: usize) -> Peers {
        Peers {
            n,
            src: vec![0; n],
            own: Vec::new(),
            heard: Vec::new(),
            layers: Vec::new(),
            free: Vec::new(),
            whole: None,
        }
    }

    pub fn len(&self) -> usize {
        self.n
    }

    /// The tick of peer j's latest pose (`None`: no pose; `Some(None)`: one of an old epoch).
    #[inline]
    pub fn tick(&self, j: usize) -> Option<Option<u64>> {
        match self.src[j] {
            0 => self.own.get(j).copied().flatten().map(|e| e.tick),
            s => Some(Some(self.layers[s as usize - 1].as_ref().expect("a peer points at a held layer").batch.tick[j])),
        }
    }

    /// Peer j's latest pose.
    #[inline]
    pub fn get(&self, j: usize) -> Option<Entry> {
        match self.src[j] {
            0 => self.own.get(j).copied().flatten(),
            s => {
                let l = self.layers[s as usize - 1].as_ref().expect("a peer points at a held layer");
                Some(Entry::of(&l.batch.pose(j), l.at))
            }
        }
    }

    /// Whether `ids` is the whole team in id order (what [`Peers::whole_batch`] and
    /// [`Peers::positions`] are told: the caller knows it from when its list last changed).
    pub fn is_everyone(&self, ids: &[u32]) -> bool {
        ids.len() == self.n && ids.iter().enumerate().all(|(k, &j)| k == j as usize)
    }

    /// The batch every robot (`everyone`: the members are the whole team, in id order) has its
    /// latest pose from, but for us: [`PoseBatch::positions`] are then their positions, ours
    /// that batch's.
    pub fn whole_batch(&self, everyone: bool) -> Option<Arc<PoseBatch>> {
        let l = self.whole?;
        everyone.then(|| self.layers[l.0 as usize - 1].as_ref().expect("a peer points at a held layer").batch.clone())
    }

    /// Appends the latest position of each of `ids` to `q` (`none` for a peer without one;
    /// `everyone`: `ids` is the whole team in id order, [`Peers::is_everyone`]).
    pub fn positions(&self, ids: &[u32], everyone: bool, none: Vec3, q: &mut Vec<Vec3>) {
        debug_assert_eq!(everyone, self.is_everyone(ids));
        if let Some(l) = self.whole.filter(|_| everyone) {
            // The whole team from one batch: its positions as they are (ours, not in it: `none`).
            let batch = &self.layers[l.0 as usize - 1].as_ref().expect("a peer points at a held layer").batch;
            let start = q.len();
            q.extend_from_slice(&batch.pos);
            for (j, p) in q[start..].iter_mut().enumerate() {
                if self.src[j] == 0 {
                    *p = self.own.get(j).copied().flatten().map_or(none, |e| e.pos);
                }
            }
            return;
        }
        // The layer of the last peer read, kept: a team's poses mostly come in one batch.
        let mut held: (u32, Option<&PoseBatch>) = (0, None);
        q.extend(ids.iter().map(|&id| {
            let j = id as usize;
            match self.src[j] {
                0 => self.own.get(j).copied().flatten().map_or(none, |e| e.pos),
                s => {
                    if held.0 != s {
                        held = (s, self.layers[s as usize - 1].as_ref().map(|l| &*l.batch));
                    }
                    held.1.expect("a peer points at a held layer").pos[j]
                }
            }
        }));
    }

    /// Whether we have any pose of peer j.
    #[inline]
    pub fn has(&self, j: usize) -> bool {
        self.src[j] != 0 || self.own.get(j).is_some_and(Option::is_some)
    }

    /// When peer j's latest pose arrived (−∞ before any).
    #[inline]
    pub fn heard(&self, j: usize) -> f64 {
        match self.src[j] {
            0 => self.heard.get(j).copied().unwrap_or(f64::NEG_INFINITY),
            s => self.layers[s as usize - 1].as_ref().expect("a peer points at a held layer").at,
        }
    }

    /// Peer j's latest pose is `e`, which arrived when it says.
    #[inline]
    pub fn set(&mut self, j: usize, e: Entry) {
        self.set_heard(j, e, e.at);
    }

    /// Peer j's latest pose is `e`; its latest arrival `heard`.
    pub fn set_heard(&mut self, j: usize, e: Entry, heard: f64) {
        self.whole = None;
        self.src[j] = 0;
        if self.own.is_empty() {
            self.own = vec![None; self.n];
            self.heard = vec![f64::NEG_INFINITY; self.n];
        }
        self.own[j] = Some(e);
        self.heard[j] = heard;
    }

    /// Holds `batch`, received at `at`, to take poses from ([`Peers::take`]).
    pub fn open(&mut self, batch: &Arc<PoseBatch>, at: f64) -> LayerId {
        if self.free.is_empty() && self.layers.len() >= LAYERS {
            self.collect();
        }
        let layer = Some(Layer { batch: batch.clone(), at });
        let slot = match self.free.pop() {
            Some(s) => {
                self.layers[s as usize] = layer;
                s
            }
            None => {
                self.layers.push(layer);
                self.layers.len() as u32 - 1
            }
        };
        LayerId(slot + 1)
    }

    /// Peer j's latest pose is its row of `layer`.
    #[inline]
    pub fn take(&mut self, j: usize, layer: LayerId) {
        self.whole = None;
        self.src[j] = layer.0;
    }

    /// Every peer's latest pose is its row of `layer` (which holds every robot's), but `me`'s.
    pub fn take_all(&mut self, layer: LayerId, me: usize) {
        self.src.fill(layer.0);
        self.src[me] = 0;
        self.whole = Some(layer);
    }

    /// Lets go of the batches no peer points at (one pass over the peers, every few batches).
    fn collect(&mut self) {
        let mut used = vec![false; self.layers.len()];
        match self.whole {
            // Every peer points at that one (what changes a peer's source forgets `whole`).
            Some(l) => used[l.0 as usize - 1] = true,
            None => {
                for &s in &self.src {
                    if s != 0 {
                        used[s as usize - 1] = true;
                    }
                }
            }
        }
        for (k, (slot, used)) in self.layers.iter_mut().zip(used).enumerate() {
            if !used && slot.take().is_some() {
                self.free.push(k as u32);
                if self.whole == Some(LayerId(k as u32 + 1)) {
                    self.whole = None;
                }
            }
        }
    }

    /// Applies `f` to every peer's pose, in place (a new epoch of the world). A pose of a batch
    /// becomes one of our own.
    pub fn update_all(&mut self, mut f: impl FnMut(&mut Entry) -> bool) {
        for j in 0..self.n {
            if let Some(mut e) = self.get(j) {
                if f(&mut e) {
                    let heard = self.heard(j);
                    self.set_heard(j, e, heard);
                }
            }
        }
    }
}

/// The formation of the whole team, computed once for every agent that shares this (the
/// in-process team's agents: each would otherwise hold its own copy of the same C_b⁺).
#[derive(Default)]
pub struct FullTeam(OnceLock<Option<Arc<Formation>>>);

impl FullTeam {
    /// The formation of sub-team `ids` of `mission`: the shared one when `ids` is the whole
    /// team, else built (`Formation::sub_team`, the one construction: the shared one is the
    /// same value).
    pub(crate) fn formation(&self, mission: &Mission, ids: &[usize]) -> Option<Arc<Formation>> {
        let build = || Formation::sub_team(mission.dim, &mission.shape, ids).ok().map(Arc::new);
        let whole = ids.len() == mission.n() && ids.iter().enumerate().all(|(k, &j)| k == j);
        if whole {
            self.0.get_or_init(build).clone()
        } else {
            build()
        }
    }
}
