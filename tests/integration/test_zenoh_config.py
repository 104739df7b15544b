"""The example Zenoh configs under config/zenoh load, and the session config keeps to our rules."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from apf_companion.config import ZenohConfig
from apf_companion.errors import ConfigError
from apf_companion.links.zenoh import ZenohLink, session_config
from tests.helpers import free_tcp_port

EXAMPLES = sorted((Path(__file__).parents[2] / "config" / "zenoh").glob("*.json5"))


def test_examples_exist() -> None:
    """There is an example for each documented setting."""
    names = {p.stem for p in EXAMPLES}
    assert {"peer-loopback", "client-router", "tls-client", "mtls-peer", "acl-peer"} <= names


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_example_is_valid_zenoh_config(path: Path) -> None:
    """Each example parses as a Zenoh config and keeps multicast scouting off."""
    conf = session_config(ZenohConfig(config_file=str(path)))
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False


def test_file_values_kept_unless_overridden() -> None:
    """With a file, mode/listen/connect come from it unless the daemon config sets them."""
    path = next(p for p in EXAMPLES if p.stem == "client-router")
    kept = session_config(ZenohConfig(config_file=str(path)))
    assert json.loads(kept.get_json("mode")) == "client"
    overridden = session_config(ZenohConfig(config_file=str(path), connect=("tcp/10.0.0.1:1",)))
    assert json.loads(overridden.get_json("connect/endpoints")) == ["tcp/10.0.0.1:1"]


def test_default_is_loopback_peer_without_multicast() -> None:
    """Without a file: a peer on loopback, multicast scouting off."""
    conf = session_config(ZenohConfig())
    assert json.loads(conf.get_json("mode")) == "peer"
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False


@pytest.mark.parametrize("stem", ["peer-loopback", "acl-peer"])
def test_example_opens_a_session(stem: str) -> None:
    """The loopback and ACL examples open a working link (listen moved to a free port)."""
    path = next(p for p in EXAMPLES if p.stem == stem)
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    with ZenohLink(ZenohConfig(config_file=str(path), listen=(endpoint,)), "vehicle1") as link:
        assert not link.session.is_closed()


@pytest.mark.parametrize(
    ("text", "words"),
    [(None, "No such file"), ("{mode: 'peer', nonsense: 1}", "nonsense"), ("{mode: ", "")],
)
def test_bad_file_is_config_error(tmp_path: Path, text: str | None, words: str) -> None:
    """A missing or invalid JSON5 file is a ConfigError at zenoh.config_file, naming the file."""
    path = tmp_path / "z.json5"
    if text is not None:
        path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        session_config(ZenohConfig(config_file=str(path)))
    assert info.value.path == "zenoh.config_file"
    assert str(path) in info.value.reason and words in info.value.reason
