//! The world's ROS 2 side (`[robots] kind = "ros2"`, issue 22): the session's keys, publishers
//! and graph tokens of a `sim_world::fleet::Fleet`, and the bytes between it and the node. The
//! fleet decides what a sample is; this only moves it.

use mission::exit::BadInput;
use mission::Mission;
use mission_net::driver::{control_publisher, Arrival, Inbox, Lane};
use sim_world::fleet::{Fleet, Outgoing};
use sim_world::node::{Transmit, WorldNode};
use zenoh::pubsub::Publisher;
use zenoh::qos::Priority;

/// A ROS 2 mission's fleet on the world's session.
pub struct FleetLink {
    fleet: Fleet,
    pubs: Vec<Publisher<'static>>,
    /// The team's topics (`Fleet::team_keys`).
    team_pubs: Vec<Publisher<'static>>,
    /// Held for their liveliness; dropping them undeclares them.
    _declared: Vec<Box<dyn std::any::Any + Send>>,
}

/// The ROS 2 missions' own refusals of the world's options (`Mission::runner_refusal`, as
/// `mission run` gives them).
pub fn check(mission: &Mission, lockstep: bool, real_robots: bool) -> Result<(), BadInput> {
    mission.runner_refusal(lockstep, real_robots).map_or(Ok(()), |why| Err(BadInput(why)))
}

impl FleetLink {
    /// The fleet of `mission` (none for sim-world's own robots) declared on `session`: what it
    /// listens on into `inbox`, its publishers and its graph tokens. `recorder`: real robots.
    pub async fn declare(
        session: &zenoh::Session,
        inbox: &mut Inbox,
        mission: &Mission,
        recorder: bool,
    ) -> zenoh::Result<Option<FleetLink>> {
        let zid = session.zid().to_string();
        let Some(fleet) = Fleet::new(mission, &zid, recorder) else { return Ok(None) };
        let mut declared: Vec<Box<dyn std::any::Any + Send>> = Vec::new();
        for key in fleet.listen_keys() {
            declared.push(Box::new(inbox.subscribe(session, key, Lane::Commands, false).await?));
        }
        let mut pubs = Vec::new();
        for key in fleet.publish_keys() {
            pubs.push(control_publisher(session, key.clone(), Priority::RealTime).await?);
        }
        // For RViz2 and Foxglove, below the control loop's priority, as deformo's own frames.
        let mut team_pubs = Vec::new();
        for key in fleet.team_keys() {
            team_pubs.push(control_publisher(session, key.clone(), Priority::DataLow).await?);
        }
        for token in fleet.graph_tokens(&zid, mission.n() as u32) {
            declared.push(Box::new(session.liveliness().declare_token(token).await?));
        }
        Ok(Some(FleetLink { fleet, pubs, team_pubs, _declared: declared }))
    }

    /// Publishes `t` if it is the fleet's (`Fleet::outgoing`); returns whether it was. A frame
    /// also becomes the team's topics now and then (`Fleet::team`), and stays the team's.
    pub async fn publish(&mut self, node: &WorldNode, t: &Transmit) -> bool {
        let unix_ns = mission_net::unix_ns();
        for s in self.fleet.team(t, unix_ns) {
            if let Err(e) = self.team_pubs[s.which].put(s.payload).attachment(s.attachment.to_vec()).await {
                tracing::warn!(topic = s.which, error = %e, "publishing a team topic failed");
            }
        }
        let Outgoing::Robot(sample) = self.fleet.outgoing(node, t, unix_ns) else { return false };
        if let Some(p) = sample {
            if let Err(e) = self.pubs[p.robot as usize].put(p.payload).attachment(p.attachment.to_vec()).await {
                tracing::warn!(robot = p.robot, error = %e, "publishing a pose failed");
            }
        }
        true
    }

    /// Hands `a` to the node if it is the fleet's (`Fleet::arrival`); returns whether it was.
    pub fn arrival(&mut self, node: &mut WorldNode, a: &Arrival, now: f64) -> bool {
        let Arrival::Msg { key, bytes } = a else { return false };
        self.fleet.arrival(node, key, bytes, now)
    }
}
