"""CURVE on the link: encrypted and authenticated; a client with the wrong key gets nothing
and moves nothing, and the refusal is counted on the DAQ side."""
from __future__ import annotations

import time

import numpy as np
import pytest
from test_hw_daq import TIMEOUT_S, wait_state

from quad_hw_bridge.curve_keys import main as make_keys
from quad_hw_bridge.link import DaqLink, LinkConfig
from quad_hw_bridge.loopback import loopback_config, server_thread
from quad_hw_bridge.protocol import Counter
from quad_hw_bridge.transport import ClientCurve, CurveKeyError, create_keys


def _curve_cfg(keys, clients_dir=True):
    return loopback_config(curve_enabled=True, curve_server_secret_file=str(keys["server_secret"]),
                           curve_clients_dir=str(keys["clients_dir"]) if clients_dir else "")


def test_authorised_client_talks_over_curve(tmp_path):
    keys = create_keys(tmp_path / "keys")
    cfg = _curve_cfg(keys)
    with server_thread(cfg):
        link = DaqLink(LinkConfig(cfg.state_endpoint, cfg.command_endpoint,
                                  ClientCurve(str(keys["client_secret"]), str(keys["server_public"]))))
        try:
            f = wait_state(link, lambda f: f.counters[Counter.CMD_APPLIED] >= 5, "commands over CURVE",
                           command=lambda f: np.full(12, 0.5))
            assert f.counters[Counter.AUTH_FAILURES] == 0
        finally:
            link.close()


@pytest.mark.slow
@pytest.mark.parametrize("wrong", ["client_key", "server_key"])
def test_client_with_the_wrong_key_is_refused(tmp_path, wrong):
    keys = create_keys(tmp_path / "keys")
    other = create_keys(tmp_path / "other")  # keys the server does not know
    cfg = _curve_cfg(keys)
    good = ClientCurve(str(keys["client_secret"]), str(keys["server_public"]))
    bad = (ClientCurve(str(other["client_secret"]), str(keys["server_public"])) if wrong == "client_key"
           else ClientCurve(str(keys["client_secret"]), str(other["server_public"])))
    with server_thread(cfg) as server:
        intruder = DaqLink(LinkConfig(cfg.state_endpoint, cfg.command_endpoint, bad))
        observer = None
        try:
            deadline = time.monotonic() + 3.0
            while time.monotonic() < deadline:
                assert intruder.poll(0.05) == []  # never a state for the intruder
                intruder.send_command(np.full(12, 5.0), None)
            # The good client talks only after the intruder is gone: libzmq 4.3.5 can abort on a
            # ZAP race when both are active at once (see quad_hw_bridge/transport.py).
            intruder.close()
            intruder_stats = intruder.stats
            intruder = None
            observer = DaqLink(LinkConfig(cfg.state_endpoint, cfg.command_endpoint, good))
            if wrong == "client_key":  # the server sees and counts the refused handshakes
                f = wait_state(observer, lambda f: f.counters[Counter.AUTH_FAILURES] >= 1, "an auth failure")
            else:  # the client cannot even complete its side of the handshake
                f = wait_state(observer, lambda f: True, "a state for the good client")
            assert f.counters[Counter.CMD_APPLIED] == 0 and np.all(f.applied_v == 0)
            assert intruder_stats.received == 0 and intruder_stats.send_dropped > 0  # no connection to send on
            assert server.stats.counters[Counter.CMD_REJECTED] == 0  # nothing got as far as decoding
        finally:
            for link in (intruder, observer):
                if link is not None:
                    link.close()


@pytest.mark.slow
def test_plain_client_cannot_talk_to_a_curve_server(tmp_path):
    keys = create_keys(tmp_path / "keys")
    cfg = _curve_cfg(keys, clients_dir=False)  # any client key, but CURVE required
    with server_thread(cfg):
        plain = DaqLink(LinkConfig(cfg.state_endpoint, cfg.command_endpoint))
        try:
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                assert plain.poll(0.05) == []
                plain.send_command(np.full(12, 5.0), None)
        finally:
            plain.close()


def test_key_files_are_checked(tmp_path, capsys):
    assert make_keys([str(tmp_path / "k")]) == 0
    assert "server_secret" in capsys.readouterr().out
    with pytest.raises(CurveKeyError, match="does not exist"):
        DaqLink(LinkConfig(curve=ClientCurve(str(tmp_path / "nope.key_secret"), str(tmp_path / "k/server.key"))))
    with pytest.raises(CurveKeyError, match="no secret key"):
        DaqLink(LinkConfig(curve=ClientCurve(str(tmp_path / "k/client.key"), str(tmp_path / "k/server.key"))))
    with pytest.raises(ValueError, match="curve_server_secret_file"):
        loopback_config(curve_enabled=True)
    assert TIMEOUT_S > 0
