"""Prometheus metrics that every service shares (the bus adapter's own counters)."""

from __future__ import annotations

from prometheus_client import Counter, Gauge, Histogram

REJECTED = Counter(
    "greentwin_rejected_messages",
    "Messages rejected on receipt (bad JSON, schema violation, unknown topic).",
    ["service", "topic", "reason"],
)
DROPPED = Counter(
    "greentwin_dropped_messages",
    "Messages not published or not processed (disconnected, queue overflow).",
    ["service", "topic", "reason"],
)
HANDLER_ERRORS = Counter(
    "greentwin_handler_errors",
    "Exceptions raised by a message handler (the loop goes on).",
    ["service", "topic"],
)
RECONNECTS = Counter(
    "greentwin_mqtt_reconnects",
    "Broker sessions lost and re-established.",
    ["service"],
)
RECEIVED = Counter(
    "greentwin_received_messages",
    "Messages received and decoded.",
    ["service", "topic"],
)
PUBLISHED = Counter(
    "greentwin_published_messages",
    "Messages handed to the broker.",
    ["service", "topic"],
)
CONNECTED = Gauge(
    "greentwin_mqtt_connected",
    "1 while the service holds a broker session.",
    ["service"],
)
INPUT_AGE = Histogram(
    "greentwin_input_age_seconds",
    "Age of a sensed message (now − its sense stamp) when it was handed to a handler.",
    ["service", "topic"],
    buckets=(0.001, 0.002, 0.005, 0.01, 0.02, 0.03, 0.05, 0.075, 0.1, 0.15, 0.25, 0.5, 1.0),
)
