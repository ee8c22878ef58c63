//! The agent's Zenoh and tokio side: feeds the [`Agent`] machine with what arrives and with
//! wake-ups, and carries out what it returns (publishing, logging).

use crate::batch::Outbox;
use crate::epoch_file::EpochFile;
use crate::io::{AreaSubscriptions, Event};
use crate::machine::{Agent, Input, Level, Output};
use qfleet_common::protocol::TokenOwner;
use qfleet_common::wire::Encoding;
use qfleet_net::FleetKeys;
use qfleet_net::clock::Timebase;
use qfleet_net::payload::{Publishers, Urgency};
use std::time::Duration;
use tokio::sync::mpsc::{UnboundedReceiver, UnboundedSender};

/// Inputs taken in one machine step at most: a backlog that a starved process finds is read
/// in a few steps, and a flood cannot hold its ticks off for long.
const MAX_BATCH: usize = 4096;

/// Publishes what the machine says, in this agent's encoding.
pub struct AgentDriver {
    /// The state and intent keys' declared publishers.
    pub publishers: Publishers,
    /// Where every state also goes, one JSON line each (`--trajectory-out`).
    pub trajectory: std::sync::Mutex<Option<std::fs::File>>,
    pub keys: FleetKeys,
    pub encoding: Encoding,
    pub time: Timebase,
    /// The region subscribers, re-declared on each [`Output::Area`].
    pub area: tokio::sync::Mutex<AreaSubscriptions>,
    /// In a process of many robots, where states and intents go instead of their own keys.
    pub outbox: Option<std::sync::Arc<Outbox>>,
    /// For the liveliness queries the machine asks for; their answers come back as `events`.
    pub session: zenoh::Session,
    pub events: UnboundedSender<Event>,
    /// How long a liveliness query waits for its replies.
    pub query_timeout: Duration,
    /// Where the robot's epoch floor is kept (`--epoch-file`), rewritten on
    /// [`Output::EpochTaken`].
    pub epoch_file: std::sync::Mutex<Option<EpochFile>>,
}

impl AgentDriver {
    /// Run `agent` until `shutdown` resolves.
    pub async fn run(
        &self,
        agent: &mut Agent,
        mut events: UnboundedReceiver<Event>,
        shutdown: impl std::future::Future<Output = ()>,
    ) {
        tokio::pin!(shutdown);
        loop {
            let wake = self.time.instant(agent.next_wake(self.time.now()));
            let (at, input) = tokio::select! {
                biased;
                _ = &mut shutdown => break,
                event = events.recv() => match event {
                    Some(event) => event,
                    None => break,
                },
                _ = tokio::time::sleep_until(wake.into()) => (self.time.now(), Input::Wake),
            };
            // Everything else already in goes in the same step ([`Agent::step_all`]).
            let mut batch = vec![input];
            while batch.len() < MAX_BATCH
                && let Ok((_, more)) = events.try_recv()
            {
                batch.push(more);
            }
            // The machine sees time move forward only, even when an event was stamped earlier.
            let now = at.max(self.time.now());
            for output in agent.step_all(now, batch) {
                self.carry_out(agent.settings().id, output).await;
            }
        }
    }

    /// Append the state to the trajectory file, unbuffered, so a killed agent's file holds
    /// every state up to the kill.
    fn record(&self, msg: &qfleet_common::wire::StateMsg) {
        use std::io::Write;
        let mut file = self.trajectory.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(f) = file.as_mut() {
            let line = qfleet_common::wire::encode(msg, Encoding::Json);
            let written = f.write_all(&line).and_then(|()| f.write_all(b"\n"));
            if let Err(e) = written {
                tracing::warn!(robot = msg.robot, "trajectory file not written: {e}; recording stops");
                *file = None;
            }
        }
    }

    async fn carry_out(&self, id: u32, output: Output) {
        match output {
            Output::State(msg, region) => {
                self.record(&msg);
                if let Some(outbox) = &self.outbox {
                    return outbox.state(msg, region);
                }
                let key = region.map_or_else(|| self.keys.state(id), |r| self.keys.state_in(id, r));
                if let Err(e) = self.publishers.put(&key, &msg, self.encoding, Urgency::State).await {
                    tracing::warn!(robot = id, "state not sent: {e}");
                }
            }
            Output::Area(regions) => {
                // A subscriber that failed to declare only means states not heard: the machine
                // waits for what it does not hear.
                if let Err(e) = self.area.lock().await.set(&regions).await {
                    tracing::warn!(robot = id, "region subscriptions not updated: {e}");
                }
            }
            Output::Intent(msg, region) => {
                if let Some(outbox) = &self.outbox {
                    return outbox.intent(msg, region);
                }
                let key = region.map_or_else(|| self.keys.intent(id), |r| self.keys.intent_in(id, r));
                if let Err(e) = self.publishers.put(&key, &msg, self.encoding, Urgency::Intent).await {
                    tracing::warn!(robot = id, "intent not sent: {e}");
                }
            }
            Output::Moved { .. } => {}
            Output::EpochTaken(epoch) => self.keep_epoch(id, epoch),
            Output::AskTokens(owner) => self.ask_tokens(owner),
            Output::Log { level, message } => match level {
                Level::Debug => tracing::debug!(robot = id, "{message}"),
                Level::Info => tracing::info!(robot = id, "{message}"),
                Level::Warn => tracing::warn!(robot = id, "{message}"),
            },
        }
    }

    /// Keep the epoch just taken on disk, before the step's states and intents go out. A write
    /// that fails is logged and the robot goes on: the floor left is older, which a restart
    /// would read as before the flag existed (it may follow an older coordinator).
    fn keep_epoch(&self, id: u32, epoch: u64) {
        let mut file = self.epoch_file.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(f) = file.as_mut()
            && let Err(e) = f.taken(epoch)
        {
            tracing::warn!(robot = id, "epoch {epoch} not kept in {}: {e}", f.path().display());
        }
    }

    /// Ask the network for `owner`'s live tokens; each comes back as a token input that is
    /// alive.
    fn ask_tokens(&self, owner: TokenOwner) {
        let (keys, events, time) = (self.keys.clone(), self.events.clone(), self.time);
        let key = match owner {
            TokenOwner::Coordinator => keys.all_coordinators_alive(),
            TokenOwner::Robot(robot) => keys.robot_alive_any(robot),
        };
        qfleet_net::liveliness::ask(&self.session, key, self.query_timeout, move |key| {
            let input = match owner {
                TokenOwner::Coordinator => keys
                    .coordinator_zid(key)
                    .map(|zid| Input::CoordinatorToken { zid: zid.to_string(), alive: true }),
                TokenOwner::Robot(robot) => keys
                    .robot_token(key)
                    .filter(|&(id, _)| id == robot)
                    .map(|(_, zid)| Input::PeerToken { robot, zid: zid.to_string(), alive: true }),
            };
            if let Some(input) = input {
                let _ = events.send((time.now(), input));
            }
        });
    }
}
