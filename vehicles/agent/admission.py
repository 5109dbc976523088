"""Admission: who may command the vehicle, and the answer to what is refused (a mixin of
:class:`~vehicles.agent.core.VehicleCore`, sans-IO like it).

Theory of operation. A payload is decoded (size, key name, schema), its source checked
(the reserved names, the signature and its replay window, the authority's commands and
priority cap, the access list), its command and arguments validated against the registry,
the safety limits and the link state; each refusal is one ``rejected`` ack naming the
reason, counted in ``rejected``. A re-send of a command that ended gets that command's
terminal ack again and nothing else; refusals to sources not seen lately are answered
within a budget per second, so that a flood under invented names does not become a flood
of acks.
"""

from __future__ import annotations

import itertools
import logging
from collections import Counter, OrderedDict
from collections.abc import Callable
from typing import Any

from fabric import keys, messages, signing
from fabric.errors import DecodeError, InvalidKeyError
from fabric.messages import Ack
from vehicles.agent import safety
from vehicles.agent.absence import Absences
from vehicles.agent.config import SourcePolicy, VehicleConfig
from vehicles.agent.effects import (
    AUTH_REFUSALS,
    CLAIMED,
    INTERNAL_PRIORITY,
    INTERNAL_SOURCE,
    AckPublish,
    Effect,
)
from vehicles.agent.executor import Executor, Request, TokenBucket
from vehicles.agent.model import LINK_TIMEOUT_S, AutopilotModel
from vehicles.agent.registry import ArgumentError, Registry

log = logging.getLogger("vehicles.agent.core")


class Admission:
    """The core's admission of commands (its state is the core's, set up there)."""

    vehicle: str
    config: VehicleConfig
    registry: Registry
    model: AutopilotModel
    executor: Executor
    absences: Absences
    rejected: Counter[str]
    closing: bool
    resent_answers: int
    _now: float
    _out: list[Effect]
    _acks_out: int
    _fingerprint: int
    _model_version: int
    _started_wall: float
    _auto_ids: itertools.count[int]
    _answers: TokenBucket
    _unanswered_logged: int
    _ended: OrderedDict[tuple[str, str], tuple[int, AckPublish]]
    _keys: dict[str, bytes]
    _guard: signing.ReplayGuard
    _ring: signing.Keyring
    _reserved: set[str]
    _remember_end: Callable[[tuple[str, str], AckPublish, int], None]

    def _answered_again(self, source: str, cmd_id: str) -> bool:
        """A re-send of a command that ended (or was refused) gets its terminal ack again,
        the same one, and nothing else: its sender missed it (a partition, a router
        restart), and the command's life is over."""
        ended = self._ended.get((source, cmd_id))
        if ended is None or ended[0] != self._fingerprint:
            return False
        self.executor.duplicates += 1
        if self._may_answer(source):
            self.resent_answers += 1
            self._out.append(ended[1])
            self._acks_out += 1
        return True

    def _reject(
        self,
        reason: str,
        counter: str,
        ident: tuple[str, str, str],
        name: str,
        key: bytes | None = None,
    ) -> None:
        source, cmd_id, enc = ident
        seen = self.executor.remembered(source, cmd_id)
        if seen is not None and (
            counter in AUTH_REFUSALS
            or seen[0] == self._fingerprint
            or self.executor.live(source, cmd_id)
        ):
            # a re-send of a command we have, an unproven sender using its id, or another
            # command under the id of one still running: answering would put a second
            # terminal ack on the first one's id (another command under the id of one that
            # ended, from a proven sender if any, is answered)
            if counter in AUTH_REFUSALS or seen[0] != self._fingerprint:
                self.rejected[counter] += 1
            else:
                self.executor.duplicates += 1
            return
        self.rejected[counter] += 1
        if not self._may_answer(source):
            return
        cmd_id = cmd_id or f"auto-{next(self._auto_ids)}"  # as an accepted one would get
        if source == INTERNAL_SOURCE:
            # answered where the claim points (the vehicle's own ack key), never under an id
            # of the vehicle's own commands: a watcher must not read it as theirs
            cmd_id = f"{CLAIMED}{cmd_id}"
            reason = f"{reason} (answered as {cmd_id!r})"
        ack = Ack(id=cmd_id, command=name, status="rejected", vehicle=self.vehicle,
                  source=source, detail=reason)  # fmt: skip
        out = AckPublish(ack, enc, key)  # type: ignore[arg-type]
        self._out.append(out)
        self._acks_out += 1
        if counter not in AUTH_REFUSALS and source != INTERNAL_SOURCE:
            # a re-send gets this refusal again: were it judged anew, it might run after
            # its sender was told it would not (an unproven sender's refusals are not
            # kept under the ids of the source it claims)
            self._remember_end((source, cmd_id), out, self._fingerprint)

    def _decode(self, key_name: str, payload: bytes) -> tuple[Any, Any] | None:
        """The decoded command and the registered spec of its key, or None (answered)."""
        if len(payload) > messages.MAX_PAYLOAD_BYTES:
            self.rejected["oversized"] += 1  # not even the source is read: counted only
            log.warning("command of %d bytes on %s dropped", len(payload), key_name)
            return None
        registered = self.registry.get(key_name)
        self._fingerprint = hash((key_name, payload))  # tells a re-send from another command
        try:
            if registered is None:  # registered names are snake_case already
                keys.validate_name(key_name, "command name")
        except InvalidKeyError as exc:
            reason = f"{messages.printable(str(exc))} (command names in keys are snake_case)"
            self._refuse_undecoded(reason, "key", payload, key_name)
            return None
        try:
            decoded = messages.decode_command(payload, key_name)
        except DecodeError as exc:
            self._refuse_undecoded(f"malformed command: {exc}", "decode", payload, key_name)
            return None
        return decoded, registered

    def _admit(
        self,
        key_name: str,
        payload: bytes,
        now: float,
        wall: float,
        key_expr: str = "",
        attachment: bytes | None = None,
    ) -> Request | None:
        if (found := self._decode(key_name, payload)) is None:
            return None
        decoded, registered = found
        cmd, name = decoded.command, decoded.name
        ident = (cmd.source, cmd.id or f"auto-{next(self._auto_ids)}", decoded.encoding)
        if reason := self._claims_internal(cmd.source):
            self._reject(reason, "reserved", ident, name)
            return None
        key_expr = key_expr or keys.cmd(self.vehicle, key_name)
        policy, refusal = self._authenticate(cmd.source, key_expr, payload, attachment, wall)
        if refusal:
            self._reject(refusal[1], refusal[0], ident, name)
            return None
        self.absences.heard(cmd.source)
        if self._answered_again(cmd.source, ident[1]):
            return None
        key = self._keys[cmd.source] if policy is not None else None
        if self.closing:
            self._reject("the vehicle agent is shutting down", "stopping", ident, name, key)
            return None
        if reason := self._access(cmd.source, name):
            self._reject(reason, "access", ident, name, key)
            return None
        if reason := self._authorise(policy, cmd, name):
            self._reject(reason, "authority", ident, name, key)
            return None
        spec = registered if registered is not None and registered.name == name else None
        spec = spec or self.registry.get(name)  # the key may carry a thesis alias
        if spec is None:
            known = ", ".join(self.registry.names())
            self._reject(f"unknown command {name!r}; known: {known}", "unknown", ident, name, key)
            return None
        try:
            args = self.registry.validate(spec, cmd.args)
        except ArgumentError as exc:
            self._reject(str(exc), "arguments", ident, name, key)
            return None
        if reason := safety.check(args, self.model, self.config.safety):
            self._reject(reason, "safety", ident, name, key)
            return None
        if spec.needs_link and not self.model.link_up:
            reason = f"autopilot link lost: nothing heard from it for {LINK_TIMEOUT_S:g} s"
            self._reject(reason, "link", ident, name, key)
            return None
        expires = None
        if cmd.ttl_s is not None:
            age = max(0.0, wall - cmd.issued_at) if cmd.issued_at is not None else 0.0
            expires = now + cmd.ttl_s - age
        if (expires is None or expires > now) and (
            reason := self._before_start(cmd.issued_at, wall)
        ):
            self._reject(reason, "before_start", ident, name, key)
            return None
        gcs = policy is not None and (policy.gcs or cmd.source in self._gcs_names)
        priority = self._priority(cmd.priority, spec.kind != "plain", gcs, now)
        meta: dict[str, Any] = {"checked": self._model_version, "fingerprint": self._fingerprint}
        if key is not None:
            meta["key"] = key
        if not cmd.id:
            meta["auto_id"] = True
        return Request(ident[1], cmd.source, name, args, priority, spec.kind,
                       decoded.encoding, now, expires, meta)  # fmt: skip

    def _before_start(self, issued_at: float | None, wall: float) -> str:
        """Why a command issued before this agent started is not run ("" when it may be):
        the agent's run before this one may have executed it (its ack lost), and a re-send
        must never run twice. A clock set back since the start turns the check off."""
        started = self._started_wall
        if issued_at is None or not issued_at < started <= wall:
            return ""
        return (f"issued {started - issued_at:.1f} s before this vehicle agent started: its "
                "run before may have executed it, and a command never runs twice (or the "
                "sender's clock is behind)")  # fmt: skip

    def _refuse_undecoded(self, reason: str, counter: str, payload: bytes, key_name: str) -> None:
        """A command that did not decode: answered when its source can be read, counted."""
        who = messages.salvage(payload)
        if who is None:
            self.rejected[counter] += 1  # no source to answer: logged and counted
            log.warning("unanswerable command on %s: %s", messages.printable(repr(key_name)),
                        reason)  # fmt: skip
            return
        if who.note:
            reason = f"{reason} ({who.note})"
        self._reject(reason, counter, (who.source, who.id, who.encoding), key_name)

    def _may_answer(self, source: str) -> bool:
        """Refusals to sources not seen lately are answered within a budget per second
        (a flood under invented names must not become a flood of acks, one key each)."""
        if self.executor.familiar(source) or self._answers.take(self._now):
            return True
        self.rejected["unanswered"] += 1
        if self.rejected["unanswered"] >= 2 * self._unanswered_logged:
            self._unanswered_logged = self.rejected["unanswered"]
            log.warning("%d refusals to sources not seen lately left unanswered (at most "
                        "%g answered per second)", self._unanswered_logged,
                        self._answers.rate)  # fmt: skip
        return False

    def answers_first(self, source: str) -> bool:
        """Whether acks to ``source`` go before a backlog of others' (the controlling
        source, and trusted ones: a flood of others must not delay them)."""
        return source == self.executor.commander or source in self.executor.trusted

    def _claims_internal(self, source: str) -> str:
        """Why ``source`` may not be claimed by any network command, signed or not ("" when
        it may): the vehicle's own (the authority reserves more names for signed ones)."""
        if source == INTERNAL_SOURCE:
            return (f"source {source!r} is reserved for the vehicle agent's own commands: "
                    "a network command may not use it")  # fmt: skip
        return ""

    def _priority(self, priority: int, motion: bool, gcs: bool, now: float) -> int:
        """An authenticated ground station may always take over from the vehicle's own
        hold or RTL (as a pilot can leave an ArduPilot failsafe by changing mode); nobody
        else can."""
        if motion and gcs:
            holder = self.executor.holder(now)
            if holder is not None and holder.source == INTERNAL_SOURCE:
                return INTERNAL_PRIORITY + 1
        return priority

    @property
    def _gcs_names(self) -> list[str]:
        return self.config.controller_loss.gcs_sources

    def _authenticate(
        self, source: str, key_expr: str, payload: bytes, attachment: bytes | None, wall: float
    ) -> tuple[SourcePolicy | None, tuple[str, str] | None]:
        """The trusted source's policy (None: an unsigned command, allowed), or the
        refusal (counter, reason)."""
        auth = self.config.authority
        if attachment is None:
            if source in self._reserved:
                return None, ("unsigned", f"source {source!r} is reserved: its commands "
                              "must be signed (a ground station or a trusted source)")  # fmt: skip
            if not auth.anonymous:
                return None, ("unsigned", "unsigned command: this vehicle accepts only "
                              "commands signed by its trusted sources")  # fmt: skip
            return None, None
        ts_us, reason = self._ring.check(self._keys, source, signing.COMMAND, key_expr,
                                         attachment, payload)  # fmt: skip
        if reason:
            return None, ("signature", reason)
        if reason := self._guard.check(source, ts_us, wall):
            return None, ("replay", reason)
        self._guard.accept(source, ts_us)
        return auth.sources[source], None

    def _authorise(self, policy: SourcePolicy | None, cmd: messages.Command, name: str) -> str:
        """What the authority allows this source (trusted, or unsigned) to send."""
        auth = self.config.authority
        allowed = policy.commands if policy is not None else auth.anonymous_commands
        cap = policy.priority_max if policy is not None else auth.anonymous_priority_max
        who = f"source {cmd.source!r}" if policy is not None else "an unsigned source"
        if (
            "*" not in allowed
            and name not in allowed
            and messages.canonical_command(name) not in allowed
        ):
            return f"{who} may not send {name!r}"
        if cmd.priority > cap:
            return f"priority {cmd.priority} is above the cap of {who} ({cap})"
        return ""

    def _access(self, source: str, name: str) -> str:
        acl = self.config.access
        if acl.sources and source not in acl.sources:
            return f"source {source!r} is not allowed to command this vehicle"
        allowed = acl.commands.get(source)
        if allowed is not None and "*" not in allowed and name not in allowed:
            return f"source {source!r} may not send {name!r}"
        return ""
