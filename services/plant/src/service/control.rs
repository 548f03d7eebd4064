//! Requests from outside the loop (`maglev ctl`, on `maglev/<ns>/control`):
//! polled every millisecond from the loop's housekeeping, judged without
//! allocating, answered at once. An accepted switch is prepared at the next tick
//! and made at the one after, by the same [`super::switch`] as a planned one.

use maglev_runtime::control;
use maglev_types::{
    CONTROL_MAGIC, ControlRequest, ControlResponse, control_kind, control_refusal, event_kind,
};

use super::tick::Loop;
use crate::PlantModel;

/// How often the loop looks for a request, ns.
pub(super) const CONTROL_POLL_NS: u64 = 1_000_000;

impl<M: PlantModel> Loop<'_, M> {
    /// Answers every waiting request; an accepted switch is planned for the next
    /// tick.
    pub(super) fn poll_control(&mut self) {
        while let Ok(Some(req)) = self.control.receive() {
            let r = *req.payload();
            let sender = control::sender_pid(&self.streams.control, &req);
            let (reason, target) = self.judge(&r, sender);
            let tick = self.plant.tick();
            let accepted = reason == control_refusal::NONE;
            let answer = ControlResponse {
                accepted: u32::from(accepted),
                reason,
                // Polled after the tick's integration: `tick` is the next one,
                // where the loop prepares the switch (sends the align sample);
                // it makes it at the tick after.
                tick: tick + 1,
            };
            if req.send_copy(answer).is_err() {
                self.send_failures += 1;
            }
            if accepted {
                self.sw.requested = target;
                tracing::info!("plant: tick {tick}: a switch was asked for (pid {})", r.pid);
            } else {
                let slot = target
                    .and_then(|i| self.peers.get(i))
                    .map_or(u64::MAX, |p| p.slot as u64);
                tracing::warn!(
                    "plant: tick {tick}: refused a control request of pid {} ({})",
                    r.pid,
                    control_refusal::name(reason)
                );
                let sim = self.sim_ns();
                self.tel.event(
                    event_kind::SWITCH_REFUSED,
                    tick,
                    sim,
                    f64::from(r.pid),
                    [slot, u64::from(reason), 0, 0],
                );
            }
        }
    }

    /// Whether to take `r`, sent by the process `sender`: the refusal
    /// (`control_refusal::NONE` to take it) and the peer it names.
    fn judge(&self, r: &ControlRequest, sender: Option<u32>) -> (u32, Option<usize>) {
        let n = r.name.iter().position(|b| *b == 0).unwrap_or(r.name.len());
        let name = &r.name[..n];
        let peer = self.peers.iter().position(|p| p.name.as_bytes() == name);
        let reason = if r.magic != CONTROL_MAGIC {
            control_refusal::NOT_MAGLEV
        } else if self.control_key.is_some_and(|k| k != r.key) {
            control_refusal::WRONG_KEY
        } else if sender != Some(r.pid) {
            control_refusal::WRONG_PID
        } else if r.kind != control_kind::SWITCH {
            control_refusal::UNKNOWN_KIND
        } else if self.active_name.as_bytes() == name {
            control_refusal::ALREADY_ACTIVE
        } else if peer.is_none() {
            control_refusal::UNKNOWN_CONTROLLER
        } else if peer.is_some_and(|i| !self.peers[i].bound()) {
            control_refusal::CONTROLLER_LOST
        } else if self.sw.busy() {
            control_refusal::BUSY
        } else {
            control_refusal::NONE
        };
        (reason, peer)
    }
}
