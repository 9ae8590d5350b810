"""The three-node NATS cluster (nats/ configs, every broker user with its catalogue
permissions, plus the device user g1), once per session for the cluster tests."""

from __future__ import annotations

import secrets
from collections.abc import Iterator

import pytest

from shared.users import SERVICE_USERS
from tests.natscluster import NATS, NatsCluster


@pytest.fixture(scope="session")
def nats_cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[NatsCluster]:
    if NATS is None:
        pytest.skip("nats-server is not installed (apt-get install nats-server)")
    users = {u: secrets.token_hex(8) for u in (*SERVICE_USERS, "g1")}
    c = NatsCluster(tmp_path_factory.mktemp("nats"), users)
    c.start()
    yield c
    c.stop()
