"""`greentwin nats-auth`: a NATS node's users and catalogue permissions, with the passwords
from the same variables as mosquitto/make-passwd.sh; nats-server accepts what it writes."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
from typer.testing import CliRunner

from services.stack import docgen
from services.stack.cli import app
from shared.users import USERS


def env_with_passwords() -> dict[str, str]:
    # Characters that a config file would otherwise misread: quotes, '#', '$', a leading '-'.
    return {docgen.nats_password_variable(u): f'-p"w#${u}\\' for u in USERS}


def test_writes_every_user_with_its_permissions_mode_0600(tmp_path: Path) -> None:
    out = tmp_path / "authorization.conf"
    env = {**env_with_passwords(), "GREENTWIN_MQTT_EXTRA_USERS": "g1:g1-pass"}
    result = CliRunner().invoke(app, ["nats-auth", str(out)], env=env)
    assert result.exit_code == 0, result.output
    assert out.stat().st_mode & 0o777 == 0o600
    text = out.read_text()
    for user in [*USERS, "g1"]:
        assert f'user: "{user}"' in text
    assert '"greentwin.*.glove.g1.sample"' in text  # the device user: its own topics
    assert "@GREENTWIN_MQTT_PASSWORD" not in text


def test_refuses_without_every_password(tmp_path: Path) -> None:
    env = env_with_passwords()
    env.pop(docgen.nats_password_variable("predictor"))
    env = {**env, docgen.nats_password_variable("predictor"): ""}
    result = CliRunner().invoke(app, ["nats-auth", str(tmp_path / "a.conf")], env=env)
    assert result.exit_code == 2
    assert "GREENTWIN_MQTT_PASSWORD_PREDICTOR" in result.output
    assert not (tmp_path / "a.conf").exists()


@pytest.mark.skipif(shutil.which("nats-server") is None, reason="nats-server is not installed")
def test_nats_server_accepts_the_node_config_with_it(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app, ["nats-auth", str(tmp_path / "authorization.conf")], env=env_with_passwords()
    )
    assert result.exit_code == 0, result.output
    conf = (docgen.DOCS.parent / "nats" / "node.conf.in").read_text()
    fields = {"NAME": "n1", "HOST": "127.0.0.1", "CLIENT_PORT": "4222", "CLUSTER_PORT": "6222",
              "MQTT_PORT": "1883", "MONITOR_PORT": "8222", "ROUTES": "nats-route://127.0.0.1:6222",
              "STORE_DIR": str(tmp_path / "js")}  # fmt: skip
    for key, value in fields.items():
        conf = conf.replace(f"@{key}@", value)
    (tmp_path / "node.conf").write_text(conf)
    check = subprocess.run(
        ["nats-server", "-c", str(tmp_path / "node.conf"), "-t"], capture_output=True, text=True
    )
    assert check.returncode == 0, check.stderr
