"""The predictor service: glove samples in, predictions out, batched across gloves.

The sample handler only updates the glove's window and marks the glove pending (latest wins);
one worker task predicts every pending glove in one call per model and publishes. The horizon
comes from the latency probe's estimate (rounded to whole samples, clamped to the model's
horizons) unless fixed by configuration.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from services.predictor import metrics as pm
from services.predictor.engine import ModelBook, candidate_steps_deg, to_message_range
from services.predictor.glove_norm import ServiceNorms
from services.predictor.horizon import steps_for
from services.predictor.model import PredictorModel
from services.predictor.online import OnlineAdapter
from services.predictor.selector import CandidateBank, Selector, bank_for_model
from services.predictor.settings import PredictorSettings
from services.predictor.window import GloveWindow, Push
from shared.logs import event
from shared.mqtt import Bus
from shared.partition import GlovePartition
from shared.runner import make_bus
from shared.schemas import (
    JOINTS,
    GloveSample,
    Hop,
    LatencyEstimate,
    Prediction,
    now_ns,
)
from shared.topics import GLOVE_PREDICTED, GLOVE_SAMPLE, PROBE_ESTIMATE

log = logging.getLogger("greentwin.predictor")
MAX_HOPS = 16
STEP_NS = 20_000_000  # one glove sample: the model's horizons are counted in them
MIN_SAMPLES = 2  # a window this long is predicted from (padded); shorter: hold-last


@dataclass
class _Pending:
    sample: GloveSample
    rx_ns: int


class Predictor:
    """State of one predictor process (one shard)."""

    def __init__(self, bus: Bus, settings: PredictorSettings, book: ModelBook) -> None:
        self.bus = bus
        self.settings = settings
        self.book = book
        # Metric label: stable across restarts (the client id is random per process).
        self.name = bus.identity if bus.instance == "main" else f"{bus.identity}-{bus.instance}"
        self.shard, self.n_shards = settings.shard_pair()
        self.windows: dict[str, GloveWindow] = {}
        self.pending: dict[str, _Pending] = {}
        self._seen: dict[str, int] = {}  # glove → when it last sent a sample (ns)
        self.partition: GlovePartition | None = None
        self.ready = asyncio.Event()
        self.horizon_ms = (
            settings.horizon_ms if settings.horizon_ms is not None else settings.default_horizon_ms
        )
        self._first_pending_ns = 0
        # per model: its candidates and the selectors that score them per glove and horizon,
        # one for full windows and one for short ones (after a start or a gap, padded)
        self._banks: dict[int, tuple[CandidateBank, Selector, Selector]] = {}
        self._truths: dict[str, list[tuple[int, np.ndarray]]] = {}  # glove → (seq, degrees)
        self.online = OnlineAdapter(book.default, settings, self.name) if settings.online else None
        self.glove_norms = ServiceNorms(settings.glove_norm, max_gloves=settings.max_gloves)
        pm.HORIZON.labels(self.name).set(self.horizon_ms)

    def bank(self, model: PredictorModel) -> tuple[CandidateBank, Selector, Selector]:
        got = self._banks.get(id(model))
        if got is None:
            bank = bank_for_model(model)
            sel = Selector(bank.names, max_gloves=self.settings.max_gloves)
            short = Selector(bank.names, max_gloves=self.settings.max_gloves)
            got = self._banks[id(model)] = (bank, sel, short)
        return got

    def selector_for(self, model: PredictorModel, *, short: bool = False) -> Selector:
        _, full, short_windows = self.bank(model)
        return short_windows if short else full

    def register(self) -> None:
        if self.n_shards > 1:
            # Only this shard's gloves reach this process (shared/partition.py).
            self.partition = GlovePartition(
                self.bus,
                self.shard,
                self.n_shards,
                self.on_sample,
                in_order=True,
                on_stale=self.on_late_sample,
            )
            self.partition.register()
        else:
            # Every sample in order, not only the newest: the window needs each one (a
            # superseded sample would be a gap, and a gap starts the window over).
            self.bus.subscribe(
                GLOVE_SAMPLE, self.on_sample, in_order=True, on_stale=self.on_late_sample
            )
        self.bus.subscribe(PROBE_ESTIMATE, self.on_estimate, link=self.settings.link)

    async def serve(self) -> None:
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self.worker(), name="predictor.worker")
            if self.online is not None:
                tg.create_task(self.online.run(), name="predictor.online")

    # -- handlers (quick) -----------------------------------------------------------------
    async def on_sample(self, sample: GloveSample, params: Mapping[str, str]) -> None:
        rx = now_ns()
        win = self._take(sample, params, rx)
        if win is None:
            return
        glove = sample.glove
        if self.online is not None:
            self.online.observe(glove, win)
        if glove in self.pending:
            pm.COALESCED.labels(self.name).inc()
        if not self.pending:
            self._first_pending_ns = rx
        self.pending[glove] = _Pending(sample, rx)
        self.ready.set()
        # Under load the message loop does not yield while messages are queued, so the worker
        # would starve: flush from here once the oldest pending sample has waited long enough.
        if (
            rx - self._first_pending_ns >= self.settings.flush_ms * 1e6
            or len(self.pending) >= self.settings.max_batch
        ):
            await self.flush()

    async def on_late_sample(self, sample: GloveSample, params: Mapping[str, str]) -> None:
        """A sample past the age limit: nothing is predicted from it (a prediction from it
        would be as late), but it is history: it goes into the window and scores what was
        aimed at it, so the window has no gap."""
        self._take(sample, params, now_ns())

    def _take(self, sample: GloveSample, params: Mapping[str, str], rx: int) -> GloveWindow | None:
        """The sample into its glove's window (and its truth queued for scoring); the window,
        or None when the sample was refused or dropped."""
        glove = sample.glove
        if glove != params.get("glove"):
            pm.SAMPLES.labels(self.name, "topic_mismatch").inc()
            event(log, logging.WARNING, "sample_topic_mismatch", glove=glove, topic=params)
            return None
        win = self.windows.get(glove)
        if win is None:
            if len(self.windows) >= self.settings.max_gloves and not self._evict_idle(rx):
                pm.SAMPLES.labels(self.name, "too_many_gloves").inc()
                return None
            win = self.windows[glove] = GloveWindow(restart_gap=self.settings.restart_gap)
            pm.GLOVES.labels(self.name).set(len(self.windows))
        self._seen[glove] = rx
        outcome = win.push(sample.seq, sample.t_sense_ns, sample.hand.as_array())
        pm.SAMPLES.labels(self.name, outcome.value).inc()
        if outcome in (Push.DUPLICATE, Push.OUT_OF_ORDER):
            event(
                log, logging.DEBUG, "sample_dropped", glove=glove, seq=sample.seq, why=outcome.value
            )
            return None
        self.glove_norms.observe(  # per-glove normalization (glove_norm.py): the glove's range
            self.book.for_user(sample.user), glove, win.newest(), calibrated=sample.user is not None
        )
        if outcome in (Push.GAP, Push.RESTART):
            event(
                log,
                logging.INFO,
                "window_restarted",
                glove=glove,
                seq=sample.seq,
                why=outcome.value,
            )
        if outcome is Push.APPENDED:
            # scored in hindsight with the next batch (every sample, coalesced or not)
            self._truths.setdefault(glove, []).append((sample.seq, win.newest()))
        else:
            self._truths.pop(glove, None)
            for sel in self.bank(self.book.for_user(sample.user))[1:]:
                sel.reset_pending(glove)
        return win

    def _evict_idle(self, now: int) -> bool:
        """Make room for a new glove by forgetting one silent for 30 s (bounded state)."""
        glove, seen = min(self._seen.items(), key=lambda kv: kv[1], default=("", now))
        if now - seen < 30_000_000_000:
            return False
        self.windows.pop(glove, None)
        self._truths.pop(glove, None)
        for _, sel, short in self._banks.values():
            sel.forget(glove)
            short.forget(glove)
        self._seen.pop(glove, None)
        self.pending.pop(glove, None)
        return True

    async def on_estimate(self, est: LatencyEstimate, params: Mapping[str, str]) -> None:
        if self.settings.horizon_ms is not None:
            return
        self.horizon_ms = max(0.0, est.one_way_ms)
        pm.HORIZON.labels(self.name).set(self.horizon_ms)

    # -- the worker -----------------------------------------------------------------------
    def predict_pending(self) -> list[tuple[str, Prediction]]:
        """Predict every pending glove (batched per model); returns what to publish."""
        batch, self.pending = self.pending, {}
        # the truths of the batch's gloves (a late sample's wait for its glove's next batch)
        truths = {g: self._truths.pop(g) for g in batch if g in self._truths}
        groups: dict[tuple[int, bool], tuple[PredictorModel, list[str]]] = {}
        out: list[tuple[str, Prediction]] = []
        for glove, item in batch.items():
            win = self.windows[glove]
            if len(win) < MIN_SAMPLES:  # hold-last, honest about it: horizon 0, no trajectory
                out.append((glove, self._prediction(item, (), 0, np.zeros((0, 7)), "hold")))
                continue
            model = self.book.for_user(item.sample.user)
            groups.setdefault((id(model), not win.full), (model, []))[1].append(glove)
        for (_, short), (model, gloves) in groups.items():
            ks = tuple(sorted(model.horizons))
            k_head = steps_for(self.horizon_ms, ks)
            wins = np.stack([self.windows[g].array(padded=True) for g in gloves])
            bank, sel = self.bank(model)[0], self.selector_for(model, short=short)
            norm = model.normalizer
            t0 = time.perf_counter()
            seen = [(g, q, a) for g in gloves for q, a in truths.pop(g, ())]
            if seen:
                for s in self.bank(model)[1:]:
                    s.observe_batch(
                        [g for g, _, _ in seen],
                        [q for _, q, _ in seen],
                        norm.transform(np.stack([a for _, _, a in seen])),
                    )
            # every candidate at every horizon (K, C, N, 7), the selector's choice per step;
            # with per-glove normalization the learned candidates see each glove's mapped window
            maps = self.glove_norms.maps(model, gloves)
            cands = norm.transform(candidate_steps_deg(bank, norm, wins, ks, maps))
            seqs = [batch[g].sample.seq for g in gloves]
            per_step, served = sel.serve_steps(gloves, seqs, ks, cands)  # (K, N, 7)
            names = per_step[ks.index(k_head)]
            hands = to_message_range(norm.inverse(served).reshape(-1, served.shape[-1]))
            hands = hands.reshape(served.shape)
            pm.INFERENCE.labels(self.name).observe((time.perf_counter() - t0) / len(gloves))
            if self.online is not None and model is self.book.default:
                self.online.predicted(gloves, [self.windows[g] for g in gloves], k_head)
            for n, (glove, name) in enumerate(zip(gloves, names, strict=True)):
                label = model.name if name == "learned" else name
                out.append((glove, self._prediction(batch[glove], ks, k_head, hands[:, n], label)))
        return out

    def _prediction(
        self, item: _Pending, ks: Sequence[int], k_head: int, hands: np.ndarray, name: str
    ) -> Prediction:
        """The trajectory (a hand per step of `ks`, degrees in the message's range) with the
        step `k_head` as its headline; no steps: hold-last, horizon 0."""
        s = item.sample
        # One validation of plain values (a NaN or an angle out of range is refused here):
        # 2-3x cheaper than building the nested models one by one.
        points = tuple(
            {"t_target_ns": s.t_sense_ns + k * STEP_NS, "hand": dict(zip(JOINTS, h, strict=True))}
            for k, h in zip(ks, hands.tolist(), strict=True)
        )
        head = next((p for k, p in zip(ks, points, strict=True) if k == k_head), None)
        hop = Hop(service="predictor", rx_ns=item.rx_ns, tx_ns=now_ns())
        return Prediction.model_validate(
            {
                "glove": s.glove,
                "seq": s.seq,
                "t_sense_ns": s.t_sense_ns,
                "horizon_ms": 20.0 * k_head if head is not None else 0.0,
                "t_target_ns": head["t_target_ns"] if head is not None else s.t_sense_ns,
                "hand": head["hand"] if head is not None else s.hand,
                "points": points,
                "predictor": name,
                "real": s.hand,
                "hops": (*s.hops, hop)[-MAX_HOPS:],
            }
        )

    async def flush(self) -> None:
        """Predict and publish everything pending."""
        if not self.pending:
            return
        try:
            todo = self.predict_pending()
        except Exception:
            log.exception("prediction_failed")
            return
        for glove, pred in todo:
            if await self.bus.publish(GLOVE_PREDICTED, pred, glove=glove):
                pm.PREDICTIONS.labels(self.name, pred.predictor).inc()

    async def worker(self) -> None:
        while True:
            await self.ready.wait()
            self.ready.clear()
            await self.flush()
            await asyncio.sleep(0)


async def run(bus: Bus, settings: PredictorSettings) -> None:
    default = PredictorModel.load(settings.model)
    book = ModelBook(default, settings.models_dir)
    async with contextlib.AsyncExitStack() as stack:
        # A shard may own several greenhouses: one session and one Predictor per site, one
        # model book for all (each site's gloves and windows stay apart).
        others = [
            make_bus("predictor", bus.settings.model_copy(update={"site": site}), settings)
            for site in dict.fromkeys(s for s in settings.sites if s != bus.site)
        ]
        predictors = [Predictor(b, settings, book) for b in (bus, *others)]
        for p in predictors:
            p.register()  # before the sessions start: one SUBSCRIBE each
        for other in others:
            await stack.enter_async_context(other)
        await _serve(predictors, settings, default)


async def _serve(
    predictors: list[Predictor], settings: PredictorSettings, default: PredictorModel
) -> None:
    event(
        log,
        logging.INFO,
        "predictor_ready",
        model=str(settings.model),
        kind=default.kind,
        horizons_ms=[20 * k for k in default.horizons],
        shard=settings.shard,
        online=settings.online,
        sites=[p.bus.site for p in predictors],
    )
    async with asyncio.TaskGroup() as tg:
        for p in predictors:
            tg.create_task(p.serve(), name=f"predictor.{p.bus.site}")
