//! The team's key expressions, all under the team's namespace `deformo/<team>`, and their
//! parsing. Pure string work: the nodes parse what they receive here, the drivers only declare.
//!
//! | key                         | from → to       | body                 |
//! |-----------------------------|-----------------|----------------------|
//! | `deformo/<team>/mission`    | world queryable | `Mission`            |
//! | `deformo/<team>/sense/<i>`  | world → robot i | `Sensed`             |
//! | `deformo/<team>/pose/<i>`   | robot i → team  | `Pose`               |
//! | `deformo/<team>/cmd/<i>`    | robot i → world | `Command`            |
//! | `deformo/<team>/event/<i>`  | robot i → world | `Event`              |
//! | `deformo/<team>/stats/<i>`  | robot i → world | `Stats`              |
//! | `deformo/<team>/alive/<i>/<zid>` | liveliness | robot i's token, held by session zid |
//! | `deformo/<team>/alive/world/<zid>` | liveliness | token of the world, held by session zid (the mission is taken only from it) |
//! | `deformo/<team>/claim/<i>/<zid>` | liveliness | session zid is claiming id i (settling) |
//! | `deformo/<team>/target`     | operator → world | `Retarget`: switch to this target |
//! | `deformo/<team>/target/now` | world → anyone  | `Retargeted`: target j is active from tick k |
//! | `deformo/<team>/goal`       | world → ROS 2 robots' agents | `Switch`: this target from grid tick k (`mission::switch`) |
//! | `deformo/<team>/frame`      | world → observers | `Frame`: a sample of the run, a few per second (`mission view`) |
//! | `deformo/<team>/log`        | world → observers | `Log`: a line of `events.jsonl` |
//! | `deformo/<team>/where/<zid>` | agent → peers | where session zid listens: its locators, one per line (re-dialling after a cut) |

/// The root of every key.
pub const ROOT: &str = "deformo";

/// Key expressions of one team.
#[derive(Clone, Debug)]
pub struct Keys {
    team: String,
}

impl Keys {
    pub fn new(team: &str) -> Keys {
        Keys { team: team.to_string() }
    }

    pub fn team(&self) -> &str {
        &self.team
    }

    fn k(&self, rest: &str) -> String {
        format!("{ROOT}/{}/{rest}", self.team)
    }

    /// Every key of the team.
    pub fn all(&self) -> String {
        self.k("**")
    }
    /// Where an operator asks the world for a new target (`mission target`).
    pub fn target(&self) -> String {
        self.k("target")
    }
    /// Where the world announces the target it switched to, and from which tick.
    pub fn target_now(&self) -> String {
        self.k("target/now")
    }
    /// Where the world announces a ROS 2 team's switches of target (`mission::switch`).
    pub fn goal(&self) -> String {
        self.k("goal")
    }
    /// The world's samples for observers.
    pub fn frame(&self) -> String {
        self.k("frame")
    }
    /// The world's event lines for observers.
    pub fn log(&self) -> String {
        self.k("log")
    }
    pub fn mission(&self) -> String {
        self.k("mission")
    }
    pub fn sense(&self, id: u32) -> String {
        self.k(&format!("sense/{id}"))
    }
    /// Every robot's sensing.
    pub fn senses(&self) -> String {
        self.k("sense/*")
    }
    pub fn pose(&self, id: u32) -> String {
        self.k(&format!("pose/{id}"))
    }
    pub fn poses(&self) -> String {
        self.k("pose/*")
    }
    pub fn cmd(&self, id: u32) -> String {
        self.k(&format!("cmd/{id}"))
    }
    pub fn cmds(&self) -> String {
        self.k("cmd/*")
    }
    pub fn event(&self, id: u32) -> String {
        self.k(&format!("event/{id}"))
    }
    pub fn events(&self) -> String {
        self.k("event/*")
    }
    pub fn stats(&self, id: u32) -> String {
        self.k(&format!("stats/{id}"))
    }
    pub fn all_stats(&self) -> String {
        self.k("stats/*")
    }
    /// Robot `id`'s liveliness token, held by the session `zid` (the zid in the key lets a
    /// second claimant of the same id name the holder).
    pub fn alive(&self, id: u32, zid: &str) -> String {
        self.k(&format!("alive/{id}/{zid}"))
    }
    /// The world's liveliness token, held by the session `zid`: an agent takes the mission only
    /// from a session that holds one.
    pub fn alive_world(&self, zid: &str) -> String {
        self.k(&format!("alive/world/{zid}"))
    }
    /// Every world token.
    pub fn alive_worlds(&self) -> String {
        self.k("alive/world/*")
    }
    /// Every liveliness token of the team (robots and world).
    pub fn alive_all(&self) -> String {
        self.k("alive/**")
    }
    /// Every robot token for one id.
    pub fn alive_id(&self, id: u32) -> String {
        self.k(&format!("alive/{id}/*"))
    }
    /// Every token, claim or holder, of one id (one query sees both at one instant).
    pub fn tokens_of_id(&self, id: u32) -> String {
        self.k(&format!("*/{id}/*"))
    }
    /// Every claim token of one id.
    pub fn claims_of(&self, id: u32) -> String {
        self.k(&format!("claim/{id}/*"))
    }
    pub fn claim(&self, id: u32, zid: &str) -> String {
        self.k(&format!("claim/{id}/{zid}"))
    }
    /// Where session `zid` listens (its re-dialler's announcement; see `mission_net::redial`).
    pub fn where_(&self, zid: &str) -> String {
        self.k(&format!("where/{zid}"))
    }
    /// Every announcement of where a session listens.
    pub fn wheres(&self) -> String {
        self.k("where/*")
    }

    /// The key of a data topic.
    pub fn topic(&self, t: Topic) -> String {
        match t {
            Topic::Sense(i) => self.sense(i),
            Topic::Pose(i) => self.pose(i),
            Topic::Cmd(i) => self.cmd(i),
            Topic::Event(i) => self.event(i),
            Topic::Stats(i) => self.stats(i),
            Topic::Target => self.target(),
            Topic::TargetNow => self.target_now(),
            Topic::Goal => self.goal(),
            Topic::Frame => self.frame(),
            Topic::Log => self.log(),
        }
    }

    /// Parses a data key of this team (`deformo/<team>/pose/3` → `Pose(3)`).
    pub fn parse_topic(&self, key: &str) -> Option<Topic> {
        let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?.strip_prefix(self.team.as_str())?.strip_prefix('/')?;
        match rest {
            "target" => return Some(Topic::Target),
            "target/now" => return Some(Topic::TargetNow),
            "goal" => return Some(Topic::Goal),
            "frame" => return Some(Topic::Frame),
            "log" => return Some(Topic::Log),
            _ => {}
        }
        let (kind, id) = rest.split_once('/')?;
        let id: u32 = id.parse().ok()?;
        Some(match kind {
            "sense" => Topic::Sense(id),
            "pose" => Topic::Pose(id),
            "cmd" => Topic::Cmd(id),
            "event" => Topic::Event(id),
            "stats" => Topic::Stats(id),
            _ => return None,
        })
    }

    /// Parses a liveliness key of this team.
    pub fn parse_token(&self, key: &str) -> Option<Token> {
        let rest = key.strip_prefix(&format!("{ROOT}/{}/", self.team))?;
        let mut seg = rest.split('/');
        let kind = seg.next()?;
        let first = seg.next()?;
        match (kind, first) {
            ("alive", "world") => Some(Token::World { zid: seg.next()?.to_string() }),
            ("alive", id) => Some(Token::Robot { id: id.parse().ok()?, zid: seg.next()?.to_string() }),
            ("claim", id) => Some(Token::Claim { id: id.parse().ok()?, zid: seg.next()?.to_string() }),
            _ => None,
        }
    }

    /// The robot id at the end of `key` (`…/pose/3` → 3), if it is one.
    pub fn id_of(key: &str) -> Option<u32> {
        key.rsplit('/').next()?.parse().ok()
    }
}

/// A parsed liveliness key.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Token {
    World { zid: String },
    Robot { id: u32, zid: String },
    Claim { id: u32, zid: String },
}

/// Which sessions hold each robot id's token. Two sessions may hold the same id for a moment
/// (a refused duplicate); an id is live while at least one token for it exists.
///
/// A sorted table of (id, session) pairs, the session as its 128-bit Zenoh id: every agent keeps
/// one, so a 1 000-robot team in one simulator holds a million entries, 32 bytes each.
#[derive(Clone, Debug, Default)]
pub struct TokenTable {
    holders: Vec<(u32, u128)>,
}

impl TokenTable {
    /// Applies a Put (`up`) or Delete of robot `id`'s token held by `zid`. Returns
    /// `Some(true)` when the id became live, `Some(false)` when it stopped being live.
    pub fn apply(&mut self, id: u32, zid: &str, up: bool) -> Option<bool> {
        let key = (id, session_key(zid));
        let held = |t: &TokenTable| {
            let i = t.holders.partition_point(|&(h, _)| h < id);
            t.holders.get(i).is_some_and(|&(h, _)| h == id)
        };
        let was = held(self);
        match (self.holders.binary_search(&key), up) {
            (Err(i), true) => self.holders.insert(i, key),
            (Ok(i), false) => {
                self.holders.remove(i);
            }
            _ => {}
        }
        let is = held(self);
        (was != is).then_some(is)
    }

    /// Whether robot `id` is live: some session holds its token.
    pub fn is_live(&self, id: u32) -> bool {
        let i = self.holders.partition_point(|&(h, _)| h < id);
        self.holders.get(i).is_some_and(|&(h, _)| h == id)
    }
}

/// A session's Zenoh id (lowercase hex, at most 32 digits) as a number; anything else (a test's
/// or the simulator's name) by its FNV-1a hash, with the top bit set so it cannot meet a real id.
fn session_key(zid: &str) -> u128 {
    match u128::from_str_radix(zid, 16) {
        Ok(x) if zid.len() <= 31 => x,
        _ => {
            let mut h: u128 = 0x6c62272e07bb014262b821756295c58d;
            for b in zid.bytes() {
                h ^= b as u128;
                h = h.wrapping_mul(0x0000000001000000000000000000013B);
            }
            h | (1 << 127)
        }
    }
}

/// A data topic of the team: what a node publishes on, and what it receives from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Topic {
    /// World → robot i.
    Sense(u32),
    /// Robot i → team.
    Pose(u32),
    /// Robot i → world.
    Cmd(u32),
    /// Robot i → world.
    Event(u32),
    /// Robot i → world.
    Stats(u32),
    /// Operator → world.
    Target,
    /// World → anyone.
    TargetNow,
    /// World → the agents of ROS 2 robots.
    Goal,
    /// World → observers.
    Frame,
    /// World → observers.
    Log,
}

impl Topic {
    /// The robot id in the key, if it has one.
    pub fn id(self) -> Option<u32> {
        match self {
            Topic::Sense(i) | Topic::Pose(i) | Topic::Cmd(i) | Topic::Event(i) | Topic::Stats(i) => Some(i),
            Topic::Target | Topic::TargetNow | Topic::Goal | Topic::Frame | Topic::Log => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_and_ids() {
        let k = Keys::new("t1");
        assert_eq!(k.pose(3), "deformo/t1/pose/3");
        assert_eq!(Keys::id_of(&k.cmd(12)), Some(12));
        assert_eq!(Keys::id_of(&k.alive_world("ab")), None);
        assert_eq!(k.parse_token(&k.alive(4, "ab12")), Some(Token::Robot { id: 4, zid: "ab12".into() }));
        assert_eq!(k.parse_token(&k.claim(2, "ff")), Some(Token::Claim { id: 2, zid: "ff".into() }));
        assert_eq!(k.parse_token(&k.alive_world("ab")), Some(Token::World { zid: "ab".into() }));
        assert_eq!(k.parse_token("deformo/t1/alive/world"), None);
        assert_eq!(Keys::new("other").parse_token(&k.alive(4, "ab12")), None);
        for t in [Topic::Sense(0), Topic::Pose(3), Topic::Cmd(12), Topic::Event(1), Topic::Stats(7)] {
            assert_eq!(k.parse_topic(&k.topic(t)), Some(t));
        }
        assert_eq!(k.parse_topic("deformo/t1/pose/x"), None);
        assert_eq!(k.parse_topic("deformo/t10/pose/1"), None);
        assert_eq!(k.parse_topic("deformo/t1/alive/1/zz"), None);
    }

    #[test]
    fn token_table_counts_holders() {
        let mut t = TokenTable::default();
        assert_eq!(t.apply(1, "a", true), Some(true));
        assert_eq!(t.apply(1, "b", true), None);
        assert_eq!(t.apply(1, "a", false), None);
        assert_eq!(t.apply(1, "b", false), Some(false));
        // Real Zenoh ids, other ids in between, a Delete of a token never seen.
        let z = "1f3a9e0c44d2b6e8a0b1c2d3e4f5a6b";
        assert_eq!(t.apply(4, z, true), Some(true));
        assert_eq!(t.apply(3, "aa", true), Some(true));
        assert_eq!(t.apply(5, z, true), Some(true));
        assert_eq!(t.apply(4, "ffff", false), None);
        assert_eq!(t.apply(4, z, false), Some(false));
        assert_eq!(t.apply(3, "aa", false), Some(false));
    }
}
