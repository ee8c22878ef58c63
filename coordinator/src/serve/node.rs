//! The coordinator's Zenoh and tokio side: feeds the [`Coordinator`] machine with what arrives,
//! with wake-ups and with planned windows, and carries out what it returns. Planning runs off
//! the loop (see [`super::pipeline`]) while the robots execute the current window.

use super::io::Event;
use super::machine::{Coordinator, Input, Level, Output};
use super::pipeline::{Outcome, WindowPlanner};
use qfleet_common::wire::{Encoding, WireMessage};
use qfleet_net::FleetKeys;
use qfleet_net::clock::Timebase;
use qfleet_net::payload::{Publishers, Urgency};
use std::time::Duration;
use tokio::sync::mpsc::{UnboundedReceiver, UnboundedSender};
use tokio::task::JoinHandle;

async fn join_planning(h: &mut Option<JoinHandle<Outcome>>) -> Result<Outcome, tokio::task::JoinError> {
    match h {
        Some(handle) => handle.await,
        None => std::future::pending().await,
    }
}

/// Publishes what the machine says and runs the planner it asks for.
pub struct CoordinatorDriver {
    /// The heartbeat and plan keys' declared publishers.
    pub publishers: Publishers,
    pub keys: FleetKeys,
    pub planner: WindowPlanner,
    pub time: Timebase,
    /// For the liveliness queries the machine asks for; their answers come back as `events`.
    pub session: zenoh::Session,
    pub events: UnboundedSender<Event>,
    /// How long a liveliness query waits for its replies.
    pub query_timeout: Duration,
}

impl CoordinatorDriver {
    /// Run `machine` until `shutdown` resolves.
    pub async fn run(
        &self,
        machine: &mut Coordinator,
        mut events: UnboundedReceiver<Event>,
        shutdown: impl std::future::Future<Output = ()>,
    ) {
        tokio::pin!(shutdown);
        let mut planning: Option<JoinHandle<Outcome>> = None;
        loop {
            let wake = self.time.instant(machine.next_wake(self.time.now()));
            let (at, input) = tokio::select! {
                biased;
                _ = &mut shutdown => break,
                res = join_planning(&mut planning) => {
                    planning = None;
                    match res {
                        Ok(outcome) => (self.time.now(), Input::Planned(Box::new(outcome))),
                        Err(e) => {
                            tracing::error!("planning task failed: {e}");
                            continue;
                        }
                    }
                }
                event = events.recv() => match event {
                    Some(event) => event,
                    None => break,
                },
                _ = tokio::time::sleep_until(wake.into()) => (self.time.now(), Input::Wake),
            };
            let mut input = Some((at.max(self.time.now()), input));
            while let Some((now, next)) = input.take() {
                for output in machine.step(now, next) {
                    if let Some(answer) = self.carry_out(output, &mut planning).await {
                        input = Some((self.time.now(), answer));
                    }
                }
            }
        }
        if let Some(h) = planning {
            h.abort();
        }
    }

    /// Publish a message to the whole fleet on `key`, once in each encoding.
    async fn broadcast<T: WireMessage>(
        &self,
        key: &str,
        msg: &T,
        encodings: Vec<Encoding>,
        urgency: Urgency,
    ) {
        for enc in encodings {
            if let Err(e) = self.publishers.put(key, msg, enc, urgency).await {
                tracing::warn!("{} not sent: {e}", T::KIND);
            }
        }
    }

    /// Carry out one output; the input it answers with at once, if any.
    async fn carry_out(&self, output: Output, planning: &mut Option<JoinHandle<Outcome>>) -> Option<Input> {
        match output {
            Output::Heartbeat { msg, encodings } => {
                self.broadcast(&self.keys.heartbeat(), &msg, encodings, Urgency::Liveness).await;
            }
            Output::Relay { msg, encodings } => {
                self.broadcast(&self.keys.relayed_states(), &msg, encodings, Urgency::State).await;
            }
            Output::Send { msg, encoding } => {
                if let Err(e) =
                    self.publishers.put(&self.keys.plan(msg.robot), &msg, encoding, Urgency::Command).await
                {
                    tracing::warn!(robot = msg.robot, "plan not sent: {e}");
                }
            }
            Output::Errand { msg, encoding } => {
                if let Err(e) =
                    self.publishers.put(&self.keys.errand(msg.robot), &msg, encoding, Urgency::Command).await
                {
                    tracing::warn!(robot = msg.robot, "errand not sent: {e}");
                }
            }
            Output::Plan(job) => {
                let planner = self.planner.clone();
                if let Some(old) = planning.replace(tokio::spawn(async move { planner.plan(job).await })) {
                    old.abort();
                }
            }
            Output::CancelPlanning => {
                if let Some(h) = planning.take() {
                    h.abort();
                }
            }
            Output::WarmUp { robots, budget } => {
                // Nothing else is due before tick 0 is set, which waits for this.
                tokio::task::block_in_place(|| self.planner.warm_up(&robots, budget));
                return Some(Input::WarmedUp);
            }
            Output::AskTokens { robot } => {
                let events = self.events.clone();
                super::io::ask_robot_tokens(
                    &self.session,
                    &self.keys,
                    robot,
                    self.time,
                    events,
                    self.query_timeout,
                );
            }
            Output::Log { level, message } => match level {
                Level::Debug => tracing::debug!("{message}"),
                Level::Info => tracing::info!("{message}"),
                Level::Warn => tracing::warn!("{message}"),
            },
        }
        None
    }
}
