//! The plant's loop: everything it touches allocated before it starts, one tick
//! at a time in either mode (ARCHITECTURE.md, "Timing model").

use anyhow::Result;
use maglev_runtime::config::RunSection;
use maglev_runtime::histlog::HistLog;
use maglev_runtime::ipc::{Pub, Sub};
use maglev_runtime::telemetry::Telemetry;
use maglev_runtime::{PeriodicTimer, Termination, ipc, now_ns, rt};
use maglev_types::{
    CanonicalBuf, CommandWire as _, Described, Handshake, LoopStats, Machine, Stamped, TruthWire,
    event_kind, refusal, service_id,
};
use sha2::{Digest, Sha256};

use super::connect::{BoundAll, Ports, Streams, refuse};
use super::peers::Peer;
use super::{
    CONTROLLER_CHECK_NS, HOUSEKEEPING_NS, MAX_RELEVITATIONS, PlantOptions, REJECTION_EVENT_GAP_NS,
    RELEVITATED_FOR_S, RELEVITATED_WITHIN_M,
};
use crate::model::{Command, Sensor, Truth};
use crate::{Answer, CommandCheck, Decision, Hold, Maxima, PlantModel};

/// Counters and rate limiting of one rejection kind.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Rejections {
    pub(super) count: u64,
    pub(super) last_event_ns: u64,
}

impl Rejections {
    /// Counts one; returns whether to publish an event now.
    #[inline]
    fn note(&mut self, now: u64) -> bool {
        self.count += 1;
        if self.count == 1 || now.saturating_sub(self.last_event_ns) >= REJECTION_EVENT_GAP_NS {
            self.last_event_ns = now;
            true
        } else {
            false
        }
    }
}
/// Everything the loop touches, allocated before it starts.
pub(super) struct Loop<'a, M: PlantModel> {
    pub(super) run: &'a RunSection,
    pub(super) plant: M,
    /// The plant's control period, ns.
    pub(super) period_ns: u64,
    pub(super) sensor_pub: Pub<Sensor<M>>,
    pub(super) truth_pub: Pub<Truth<M>>,
    /// The active controller's command stream.
    pub(super) command_sub: Sub<Command<M>>,
    /// Its index in `[[controllers]]` (and in `streams.commands`).
    pub(super) active_slot: usize,
    /// The shadows and the fallback, in the order of `[[controllers]]`.
    pub(super) peers: Vec<Peer<M>>,
    /// The fallback's index in `peers`, if the run has one.
    pub(super) fallback: Option<usize>,
    /// `[run] fallback_policy`.
    pub(super) fallback_policy: maglev_runtime::controllers::FallbackPolicy,
    /// The fallback's answers are being applied: ticks in this stretch.
    pub(super) on_fallback: Option<u64>,
    /// `fallback_policy = "switch"` and the fallback took over: for good.
    pub(super) switched: bool,
    /// The active controller's name in `[[controllers]]`.
    pub(super) active_name: String,
    /// What the active controller did while it was a peer (before a switch).
    pub(super) active_stats: super::peers::PeerStats,
    /// Switches of the active controller: planned, asked for, made.
    pub(super) sw: super::switch::Switching<M>,
    /// The control service's server (`maglev ctl`).
    pub(super) control: maglev_runtime::control::ControlServer,
    /// The key a control request must carry (`--control-key`), if any.
    pub(super) control_key: Option<u64>,
    /// Next look for a control request, ns.
    pub(super) next_control_ns: u64,
    pub(super) hello_sub: Sub<Handshake>,
    /// Sensor frames, truth and align samples iceoryx2 refused to send.
    pub(super) send_failures: u64,
    /// The namespace's streams (whose publishers say who speaks).
    pub(super) streams: &'a Streams<M>,
    pub(super) term: &'a Termination,
    pub(super) tel: Telemetry,
    pub(super) jitter: HistLog,
    pub(super) exec: HistLog,
    pub(super) latency: HistLog,
    pub(super) response: HistLog,
    pub(super) hop: HistLog,
    /// When the plant started polling for the current tick's answer (realtime), ns.
    pub(super) poll_start_ns: u64,
    pub(super) hasher: Sha256,
    pub(super) canonical: CanonicalBuf,
    pub(super) bound_id: u128,
    pub(super) bound_pid: u32,
    /// The announcement of the bound controller (the last one, after a re-binding).
    pub(super) bound_hello: Handshake,
    /// The nonce a controller must announce (`--nonce`), if any.
    pub(super) nonce: Option<u64>,
    /// The process a successor must descend from (`--launcher-pid`), if any.
    pub(super) launcher_pid: Option<u32>,
    /// Times a controller was bound (1 + re-bindings after a loss).
    pub(super) bindings: u64,
    /// Times the bound controller was lost.
    pub(super) losses: u64,
    /// The first loss, tick.
    pub(super) first_lost_at: Option<u64>,
    /// Next check for a lost controller or a successor while in the safe state, ns.
    pub(super) next_controller_check_ns: u64,
    /// A recovery episode: the tick of the last command applied before the safe
    /// state, until the rotor is levitated again.
    pub(super) episode_start: Option<u64>,
    /// Ticks in a row the rotor has been levitated during an episode.
    pub(super) levitated_for: u64,
    /// Ticks the rotor must stay levitated to count as re-levitated (50 ms).
    pub(super) relevitate_ticks: u64,
    /// Seconds from each episode's start to re-levitation (the first ones).
    pub(super) relevitations: [f64; MAX_RELEVITATIONS],
    /// Episodes ended by re-levitation.
    pub(super) n_relevitations: usize,
    pub(super) misses: u64,
    pub(super) hold: Hold,
    pub(super) safe_state_ticks: u64,
    pub(super) in_safe_state: bool,
    pub(super) frames: u64,
    pub(super) truths: u64,
    pub(super) commands: u64,
    pub(super) future_tick_commands: u64,
    pub(super) rejected: Rejections,
    pub(super) invalid: Rejections,
    pub(super) clamped: Rejections,
    pub(super) late_announcements: u64,
    pub(super) controller_lost_at: Option<u64>,
    /// First tick whose truth or sensor frame held a NaN or infinity.
    pub(super) non_finite_at: Option<u64>,
    /// Tick whose published truth gets a NaN position (fault injection, tests only).
    pub(super) inject_nan_at: u64,
    /// Touchdowns seen (rate-limits the touchdown events by wall time).
    pub(super) touchdowns: Rejections,
    /// Whether the last touchdown's event was published (its liftoff is then too).
    pub(super) touchdown_published: bool,
    /// Tick at which the current contact began.
    pub(super) contact_since: u64,
    pub(super) overruns: u64,
    /// The run's largest excursions (NaN once non-finite).
    pub(super) maxima: Maxima,
    pub(super) next_housekeeping_ns: u64,
    /// Lockstep: how the plant waits for each answer (spin, then sleep until the
    /// controller rings), and the bell it rings the controller with.
    pub(super) waiter: maglev_runtime::doorbell::Waiter,
    /// Lockstep: the longest wait for one answer, ns.
    pub(super) longest_wait_ns: u64,
    /// Lockstep: `[run] lockstep_wall_limit_ms` ended the run.
    pub(super) wall_limit_reached: bool,
    /// Why each deadline miss happened.
    pub(super) miss_causes: super::misses::MissCauses,
    /// The last frame's publish stamp, ns, and how late the plant woke for its
    /// tick, ns (realtime): what a miss of its answer is judged by.
    pub(super) last_frame: (u64, u64),
}

impl<'a, M: PlantModel> Loop<'a, M> {
    /// The loop of `plant` on `ports`, bound to `bound`, at tick 0.
    #[expect(
        clippy::too_many_arguments,
        reason = "the loop's parts, each made by run_model in the order the plant needs"
    )]
    pub(super) fn start(
        run: &'a RunSection,
        plant: M,
        ports: Ports<M>,
        streams: &'a Streams<M>,
        term: &'a Termination,
        tel: Telemetry,
        hists: [HistLog; 5],
        bound: BoundAll,
        opts: &PlantOptions,
    ) -> Result<Self> {
        let Ports {
            hello_sub,
            sensor_pub,
            truth_pub,
            command_subs,
            align_pubs,
            control,
        } = ports;
        let active_slot = streams.controllers.active();
        let mut active = None;
        let mut peers = Vec::with_capacity(command_subs.len());
        for (slot, (sub, b)) in command_subs.into_iter().zip(&bound).enumerate() {
            if slot == active_slot {
                active = Some((sub, b.clone()));
            } else {
                peers.push(Peer::new(slot, &streams.controllers.0[slot], sub, b)?);
            }
        }
        let Some((command_sub, bound)) = active else {
            anyhow::bail!("the run has no active controller bound");
        };
        let fallback = peers
            .iter()
            .position(|p| p.role == maglev_runtime::controllers::Role::Fallback);
        let actuators = <Command<M> as maglev_types::Actuated>::ACTUATORS;
        let [jitter, exec, latency, response, hop] = hists;
        let period_ns = (plant.period_s() * 1e9).round() as u64;
        Ok(Loop {
            run,
            maxima: Maxima::of(&plant),
            relevitate_ticks: (RELEVITATED_FOR_S / plant.period_s()).ceil() as u64,
            plant,
            period_ns,
            sensor_pub,
            truth_pub,
            command_sub,
            active_slot,
            peers,
            fallback,
            fallback_policy: run.fallback_policy,
            on_fallback: None,
            switched: false,
            active_name: streams.controllers.0[active_slot].name.clone(),
            active_stats: super::peers::PeerStats::new(actuators)?,
            sw: super::switch::Switching::new(
                streams.controllers.switches(),
                period_ns,
                align_pubs,
            ),
            control,
            control_key: opts.control_key,
            next_control_ns: 0,
            hello_sub,
            send_failures: 0,
            streams,
            term,
            tel,
            jitter,
            exec,
            latency,
            response,
            hop,
            poll_start_ns: u64::MAX,
            hasher: Sha256::new(),
            canonical: CanonicalBuf::default(),
            bound_id: bound.id,
            bound_pid: bound.hello.pid,
            bound_hello: bound.hello,
            nonce: opts.nonce,
            launcher_pid: opts.launcher_pid,
            bindings: 1,
            losses: 0,
            first_lost_at: None,
            next_controller_check_ns: 0,
            episode_start: None,
            levitated_for: 0,
            relevitations: [0.0; MAX_RELEVITATIONS],
            n_relevitations: 0,
            misses: 0,
            hold: Hold::new(run.safe_state_after_ticks),
            safe_state_ticks: 0,
            in_safe_state: false,
            frames: 0,
            truths: 0,
            commands: 0,
            future_tick_commands: 0,
            rejected: Rejections::default(),
            invalid: Rejections::default(),
            clamped: Rejections::default(),
            late_announcements: 0,
            controller_lost_at: None,
            non_finite_at: None,
            inject_nan_at: opts.inject_nan_at_tick.unwrap_or(u64::MAX),
            touchdowns: Rejections::default(),
            touchdown_published: false,
            contact_since: 0,
            overruns: 0,
            next_housekeeping_ns: now_ns() + HOUSEKEEPING_NS,
            waiter: maglev_runtime::doorbell::Waiter::for_run(
                run,
                maglev_runtime::doorbell::Side::Plant,
                "plant",
            ),
            longest_wait_ns: 0,
            wall_limit_reached: false,
            miss_causes: super::misses::MissCauses::default(),
            last_frame: (0, 0),
        })
    }
}

impl<M: PlantModel> Loop<'_, M> {
    pub(super) fn loop_stats(&self) -> LoopStats {
        let tick = self.plant.tick();
        let mut s = LoopStats {
            service: service_id::PLANT,
            is_final: 0,
            tick,
            sim_time_ns: self.sim_ns(),
            publish_time_ns: 0,
            iterations: tick,
            deadline_misses: self.misses,
            overruns: self.overruns,
            stale_ticks: self.plant.stale_ticks(),
            safe_state_ticks: self.safe_state_ticks,
            published: self.frames,
            published_aux: self.truths,
            max_excursion: self.maxima.values,
            rejected_commands: self.rejected.count,
            invalid_commands: self.invalid.count,
            clamped_commands: self.clamped.count,
            future_tick_commands: self.future_tick_commands,
            misses_by_cause: self.miss_causes.counts(),
            ..LoopStats::default()
        };
        self.jitter.fill_jitter(&mut s);
        self.exec.fill_exec(&mut s);
        s
    }

    #[inline]
    pub(super) fn sim_ns(&self) -> u64 {
        self.plant.tick().saturating_mul(self.period_ns)
    }

    /// About once a second: loop statistics out, histogram intervals rotated, late
    /// announcements refused, the controller's presence checked.
    #[inline]
    pub(super) fn housekeeping(&mut self, now: u64) {
        if now >= self.next_control_ns {
            self.next_control_ns = now + super::control::CONTROL_POLL_NS;
            self.poll_control();
        }
        // Without the active controller's commands (the safe state, or the
        // fallback's answers applied): is it gone, and has a successor announced
        // itself? Every 10 ms, only then.
        if (self.in_safe_state || self.on_fallback.is_some() || self.controller_lost_at.is_some())
            && now >= self.next_controller_check_ns
        {
            self.next_controller_check_ns = now + CONTROLLER_CHECK_NS;
            self.check_controller();
            if self.controller_lost_at.is_some() {
                self.rebind();
            }
        }
        if now < self.next_housekeeping_ns {
            return;
        }
        self.next_housekeeping_ns = now + HOUSEKEEPING_NS;
        let s = self.loop_stats();
        self.tel.stats(s);
        self.jitter.rotate(now);
        self.exec.rotate(now);
        self.latency.rotate(now);
        self.response.rotate(now);
        self.hop.rotate(now);
        while self.controller_lost_at.is_none()
            && let Ok(Some(h)) = ipc::receive(&self.hello_sub)
        {
            // The plant is bound already: anybody else announcing is refused.
            self.late_announcements += 1;
            let tick = self.plant.tick();
            let sim = self.sim_ns();
            self.tel.event(
                event_kind::HANDSHAKE_REFUSED,
                tick,
                sim,
                f64::from(h.pid),
                [u64::from(refusal::ALREADY_BOUND), 0, 0, 0],
            );
        }
        self.check_controller();
        self.check_peers();
    }

    /// Publishes `controller_lost` once when the bound command publisher is gone, or
    /// the announced process is (a crashed process leaves its publisher behind in
    /// shared memory until its node is cleaned up). Two cheap checks: a walk of the
    /// stream's publisher table and `kill(pid, 0)`.
    #[inline]
    pub(super) fn check_controller(&mut self) {
        if self.controller_lost_at.is_none()
            && (!ipc::has_publisher(&self.streams.commands[self.active_slot], self.bound_id)
                || !rt::process_alive(self.bound_pid))
        {
            let tick = self.plant.tick();
            self.controller_lost_at = Some(tick);
            self.first_lost_at.get_or_insert(tick);
            self.losses += 1;
            // Off the hot path (once per loss): free the dead controller's ports, so
            // that a successor can create its command publisher.
            ipc::cleanup_dead_nodes();
            let sim = self.sim_ns();
            self.tel.event(
                event_kind::CONTROLLER_LOST,
                tick,
                sim,
                0.0,
                [self.losses, 0, 0, 0],
            );
        }
    }

    /// After a loss: binds the first valid announcement (magic, nonce, contract,
    /// origin) of a successor, such as a controller the launcher restarted. Off
    /// the hot path: only in the safe state, every 10 ms.
    fn rebind(&mut self) {
        while let Ok(Some((h, sender))) = ipc::receive_with_origin(&self.hello_sub) {
            let slot = super::connect::slot_of(self.streams, &h);
            let refused = h
                .refusal(&M::Machine::DESC, self.nonce)
                .or_else(|| {
                    super::connect::origin(self.streams, slot, sender, &h, self.launcher_pid)
                        .refusal(&h)
                })
                .or((slot != self.active_slot).then_some(refusal::ALREADY_BOUND));
            if let Some(reason) = refused {
                refuse(&mut self.tel, &h, reason);
                continue;
            }
            let (tick, sim) = (self.plant.tick(), self.sim_ns());
            super::connect::announce_bound(&mut self.tel, &h, slot, tick, sim);
            self.bound_id = h.publisher_id();
            self.bound_pid = h.pid;
            self.bound_hello = h;
            self.bindings += 1;
            self.controller_lost_at = None;
            let _ = ipc::update_connections(&self.command_sub);
            break;
        }
    }

    /// During a recovery episode: re-levitated once the rotor has been within
    /// [`RELEVITATED_WITHIN_M`] of the centred pose, off the bearings and under
    /// control, for [`RELEVITATED_FOR_S`].
    #[inline]
    fn note_relevitation(&mut self, tick: u64, in_contact: bool) {
        let Some(start) = self.episode_start else {
            return;
        };
        let levitated =
            !self.in_safe_state && !in_contact && self.plant.levitated(RELEVITATED_WITHIN_M);
        self.levitated_for = if levitated { self.levitated_for + 1 } else { 0 };
        if self.levitated_for >= self.relevitate_ticks {
            let secs = tick.saturating_sub(start) as f64 * self.plant.period_s();
            if self.n_relevitations < MAX_RELEVITATIONS {
                self.relevitations[self.n_relevitations] = secs;
                self.n_relevitations += 1;
            }
            let sim = self.sim_ns();
            self.tel
                .event(event_kind::RELEVITATED, tick, sim, secs, [0; 4]);
            self.episode_start = None;
            self.levitated_for = 0;
        }
    }

    #[inline]
    pub(super) fn set_safe_state(&mut self, on: bool, tick: u64) {
        if on != self.in_safe_state {
            self.in_safe_state = on;
            if on && self.commands > 0 && self.episode_start.is_none() {
                // Commands stopped (lost, stopped or crashed controller): the
                // episode runs from the last command applied.
                self.episode_start = Some(self.plant.truth().command_tick());
            }
            let kind = if on {
                event_kind::SAFE_STATE_ENTER
            } else {
                event_kind::SAFE_STATE_EXIT
            };
            let sim = self.sim_ns();
            self.tel.event(kind, tick, sim, 0.0, [0; 4]);
            if on {
                self.check_controller();
            }
        }
        if on {
            self.plant.apply_safe_state();
            self.safe_state_ticks += 1;
        }
    }

    /// Applies `cmd` (checked already; `fresh`: the active controller's answer
    /// to this tick's frame); a non-finite current after the plant's own current
    /// noise puts the plant in its safe state, counted as such.
    #[inline]
    pub(super) fn apply(&mut self, cmd: &Command<M>, tick: u64, fresh: bool) {
        self.set_safe_state(false, tick);
        self.note_applied(cmd, fresh);
        if !self.plant.apply(cmd) {
            self.in_safe_state = true;
            self.safe_state_ticks += 1;
        }
    }

    /// After each integrated period: digest, maxima, truth out.
    #[inline]
    pub(super) fn after_advance(&mut self) {
        let mut truth = self.plant.truth();
        let tick = truth.tick();
        if tick == self.inject_nan_at {
            truth.poison();
            self.maxima.values[0] = f64::NAN;
        }
        self.hasher.update(self.canonical.of(&truth));
        let now = Maxima::of_truth::<M>(&truth);
        self.maxima.include(now);
        self.note_transient(tick, &now);
        if !truth.all_finite() {
            self.note_non_finite(tick);
        }
        let now = now_ns();
        self.note_contact(tick, now);
        let in_contact = self.plant.contact().in_contact;
        self.note_relevitation(tick, in_contact);
        truth.set_publish_time_ns(now);
        if ipc::try_send(&self.truth_pub, truth) {
            self.truths += 1;
        } else {
            self.send_failures += 1;
        }
    }

    /// Touchdown and liftoff: counted always, published for the first touchdown and
    /// then at most once a second (with the matching liftoff).
    #[inline]
    fn note_contact(&mut self, tick: u64, now: u64) {
        let c = self.plant.contact();
        let was = self.touchdowns.count < c.contacts || c.in_contact;
        if !was && !self.touchdown_published {
            return;
        }
        if self.touchdowns.count < c.contacts {
            // A new touchdown this tick.
            self.contact_since = tick;
            self.touchdown_published = self.touchdowns.note(now);
            if self.touchdown_published {
                let sim = self.sim_ns();
                let n = self.touchdowns.count;
                self.tel
                    .event(event_kind::TOUCHDOWN, tick, sim, 0.0, [n, 0, 0, 0]);
            }
        } else if !c.in_contact && self.touchdown_published {
            self.touchdown_published = false;
            let sim = self.sim_ns();
            let on = tick.saturating_sub(self.contact_since);
            self.tel
                .event(event_kind::LIFTOFF, tick, sim, 0.0, [on, 0, 0, 0]);
        }
    }

    /// The first non-finite value: an event, and NaN maxima (the verdict).
    #[inline]
    fn note_non_finite(&mut self, tick: u64) {
        if self.non_finite_at.is_none() {
            self.non_finite_at = Some(tick);
            self.maxima.poison();
            let sim = self.sim_ns();
            self.tel
                .event(event_kind::NON_FINITE_STATE, tick, sim, 0.0, [0; 4]);
        }
    }

    #[inline]
    pub(super) fn publish_frame(&mut self) -> Sensor<M> {
        let mut frame = self.plant.sense();
        if !frame.all_finite() {
            self.note_non_finite(frame.tick());
        }
        frame.set_publish_time_ns(now_ns());
        if ipc::try_send(&self.sensor_pub, frame) {
            self.frames += 1;
        } else {
            self.send_failures += 1;
        }
        frame
    }

    /// Takes every queued command; rejects those of other publishers and those with
    /// non-finite values, scales those beyond the thermal limit, keeps the newest
    /// valid one (highest tick) in `newest`; returns what answered `tick`, recording
    /// the sensor-to-command latency of a valid answer.
    #[inline]
    pub(super) fn drain(
        &mut self,
        tick: u64,
        frame_pub_ns: u64,
        newest: &mut Option<Command<M>>,
    ) -> Result<Answer> {
        let mut answer = Answer::None;
        while let Some((cmd, origin)) = ipc::receive_with_origin(&self.command_sub)? {
            let now = now_ns();
            if origin != self.bound_id && self.controller_lost_at.is_some() {
                // A successor may have announced itself since the last check.
                self.rebind();
            }
            if origin != self.bound_id {
                if self.rejected.note(now) {
                    let [lo, hi] = maglev_types::split_u128(origin);
                    let (t, sim) = (self.plant.tick(), self.sim_ns());
                    let n = self.rejected.count;
                    self.tel
                        .event(event_kind::COMMAND_REJECTED, t, sim, 0.0, [n, lo, hi, 0]);
                }
                continue;
            }
            self.commands += 1;
            let cmd = match self.plant.check(&cmd) {
                CommandCheck::Valid => cmd,
                CommandCheck::NonFinite => {
                    if self.invalid.note(now) {
                        let (t, sim) = (self.plant.tick(), self.sim_ns());
                        let n = self.invalid.count;
                        self.tel
                            .event(event_kind::COMMAND_INVALID, t, sim, 0.0, [n, 0, 0, 0]);
                    }
                    if cmd.tick() == tick && answer == Answer::None {
                        answer = Answer::Invalid;
                    }
                    continue;
                }
                CommandCheck::Clamped(c, peak) => {
                    if self.clamped.note(now) {
                        let (t, sim) = (self.plant.tick(), self.sim_ns());
                        let n = self.clamped.count;
                        self.tel
                            .event(event_kind::COMMAND_CLAMPED, t, sim, peak, [n, 0, 0, 0]);
                    }
                    c
                }
            };
            let (cmd_tick, cmd_pub) = (cmd.tick(), cmd.publish_time_ns());
            if cmd_tick == tick {
                answer = Answer::Valid;
                self.latency.record(now.saturating_sub(frame_pub_ns));
                // The true round trip, from the command's own stamp, and the hop back
                // when the plant was already polling as the command was published.
                if cmd_pub >= frame_pub_ns {
                    self.response.record(cmd_pub - frame_pub_ns);
                    if cmd_pub >= self.poll_start_ns {
                        self.hop.record(now.saturating_sub(cmd_pub));
                    }
                }
            } else if cmd_tick > tick {
                self.future_tick_commands += 1;
                continue;
            } else {
                // A late answer: if its frame's deadline was missed, why.
                self.miss_causes
                    .answered(cmd_tick, cmd.receive_time_ns(), cmd_pub, now);
            }
            if newest.is_none_or(|n| cmd_tick >= n.tick()) {
                *newest = Some(cmd);
            }
        }
        self.drain_peers(tick)?;
        Ok(answer)
    }

    /// Applies what answered the previous frame: the newest valid command (held if
    /// this tick's answer was missing or invalid, unless the fallback answered:
    /// then its answer, returned), or the safe state after
    /// `safe_state_after_ticks` ticks without a valid answer in a row.
    #[inline]
    pub(super) fn decide(
        &mut self,
        k: u64,
        answer: Answer,
        newest: Option<Command<M>>,
    ) -> Option<Command<M>> {
        let fallback = self.fallback_for(answer);
        let decision = match fallback {
            Some(_) => Decision::Apply { fresh: true },
            None => self.hold.decide(answer, newest.is_some()),
        };
        if answer == Answer::None {
            self.misses += 1;
            let (frame_pub_ns, woke_late_ns) = self.last_frame;
            self.miss_causes
                .missed(k.saturating_sub(1), frame_pub_ns, woke_late_ns);
            // A lost controller's ticks are counted, not evented one by one
            // (its `controller_lost` says it).
            if self.controller_lost_at.is_none() {
                let sim = self.sim_ns();
                let a = [self.hold.stale_in_a_row, 0, 0, 0];
                self.tel
                    .event(event_kind::DEADLINE_MISS, k.saturating_sub(1), sim, 0.0, a);
            }
        }
        if let Some(cmd) = fallback {
            self.apply_fallback(k, answer, &cmd);
            return Some(cmd);
        }
        self.release_fallback(k);
        match (decision, newest) {
            (Decision::Apply { fresh }, Some(cmd)) => {
                self.apply(&cmd, k, fresh);
                if !fresh {
                    self.plant.count_stale();
                }
                self.close_peers(fresh.then_some(&cmd), None);
            }
            _ => {
                self.set_safe_state(true, k);
                self.close_peers(None, None);
            }
        }
        None
    }

    pub(super) fn realtime(
        &mut self,
        period_ns: u64,
        wait: maglev_runtime::WaitStrategy,
    ) -> Result<()> {
        let mut timer = PeriodicTimer::new(now_ns() + 1_000_000, period_ns, wait);
        let mut newest: Option<Command<M>> = None;
        let mut answer_prev = Answer::Valid;
        let mut frame_pub_ns = 0u64;
        for k in 0..self.run.ticks {
            if self.term.requested() {
                break;
            }
            let wake = timer.wait();
            self.jitter.record(wake.jitter_ns());
            if wake.skipped > 0 {
                self.overruns += wake.skipped;
                let sim = self.sim_ns();
                self.tel
                    .event(event_kind::OVERRUN, k, sim, 0.0, [wake.skipped, 0, 0, 0]);
            }
            let t0 = wake.actual_ns;
            if k > 0 {
                // Late answers to frame k-1 that arrived after the poll window.
                answer_prev = self
                    .drain(k - 1, frame_pub_ns, &mut newest)?
                    .max_with(answer_prev);
                if let Some(i) = self.switch_due() {
                    answer_prev = self.switch_to(i, (k, k - 1), answer_prev, &mut newest);
                }
                if let Some(applied) = self.decide(k, answer_prev, newest) {
                    newest = Some(applied);
                }
            } else {
                // Tick 0: no command can exist before the first frame.
                self.set_safe_state(true, k);
            }
            self.prepare_switch(k, k);
            let frame = self.publish_frame();
            frame_pub_ns = frame.publish_time_ns();
            self.last_frame = (frame_pub_ns, wake.jitter_ns());
            self.plant.advance();
            self.after_advance();
            let done = now_ns();
            self.exec.record(done - t0);
            self.housekeeping(done);
            // Busy-poll a short window for the answer, then sleep to the next deadline.
            let poll_end = (frame_pub_ns + self.run.command_poll_us * 1000)
                .min(timer.next_deadline().saturating_sub(5_000));
            answer_prev = Answer::None;
            self.poll_start_ns = now_ns();
            loop {
                let a = self.drain(k, frame_pub_ns, &mut newest)?;
                answer_prev = a.max_with(answer_prev);
                if answer_prev == Answer::Valid || now_ns() >= poll_end {
                    break;
                }
                std::hint::spin_loop();
            }
            // Not polling any more: a command published from now on waits for the
            // next tick, and its wait is no hop.
            self.poll_start_ns = u64::MAX;
        }
        Ok(())
    }
}
