"""Which gloves' samples the twin takes itself when predictions carry them (`sample_input`).

A prediction carries the sample it was made from (`Prediction.real`), so while a glove's
predictions keep coming the twin needs nothing else from that glove: half the messages of
`always` (measured: 18 % less CPU at 50 gloves, not half: a prediction costs about twice a
sample to decode, and the states are a large fixed part; docs/bench/scaling.md). A
glove whose predictions lapse (no predictor, a shard restarting, the predictor overloaded)
gets its own sample topic subscribed until its predictions come again; the gloves are known
from their retained online status (as predictor shards know them) and from their
predictions. Pure bookkeeping: the service subscribes and unsubscribes what `due` says.
"""

from __future__ import annotations

from dataclasses import dataclass, field

KEEP_NS = 1_000_000_000  # a glove's samples stay subscribed at least this long (no flapping)


@dataclass
class SampleFallback:
    gap_ns: int  # no prediction for this long: the glove's samples are taken
    max_gloves: int  # most gloves tracked (ids come from the broker) and subscribed
    online: dict[str, int] = field(default_factory=dict)  # glove → since (monotonic ns)
    last_prediction: dict[str, int] = field(default_factory=dict)
    subscribed: dict[str, int] = field(default_factory=dict)  # glove → since

    def glove_online(self, glove: str, online: bool, now: int) -> None:
        if not online:
            self.online.pop(glove, None)
            self.last_prediction.pop(glove, None)
        elif glove not in self.online and len(self.online) < 4 * self.max_gloves:
            self.online[glove] = now

    def prediction(self, glove: str, now: int) -> None:
        """A prediction (with its sample) of this glove came: it is alive and predicted."""
        if glove not in self.online:
            self.glove_online(glove, True, now)
        if glove in self.online:
            self.last_prediction[glove] = now

    def due(self, now: int) -> tuple[list[str], list[str]]:
        """(gloves to subscribe the samples of, gloves to unsubscribe) at `now`."""
        start: list[str] = []
        for glove, since in self.online.items():
            if glove in self.subscribed or len(self.subscribed) + len(start) >= self.max_gloves:
                continue
            if now - self.last_prediction.get(glove, since) > self.gap_ns:
                start.append(glove)
        stop = [
            glove
            for glove, since in self.subscribed.items()
            if glove not in self.online
            or (
                now - since >= KEEP_NS
                and now - self.last_prediction.get(glove, since) <= self.gap_ns // 2
            )
        ]
        for glove in start:
            self.subscribed[glove] = now
        for glove in stop:
            del self.subscribed[glove]
        return start, stop
