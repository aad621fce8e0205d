"""A meshcat port already taken: a clear error naming the port, through the API
and ``negfb replay --port``, and nothing written.

Measured with Drake 1.51.1: ``Meshcat(MeshcatParams(host="localhost", port=P))`` with P
held by another socket on 127.0.0.1 (or 0.0.0.0) raises ``RuntimeError("Meshcat failed to
open a websocket port.")``, naming no port; it does not move to another port.
"""

from __future__ import annotations

import socket
from collections.abc import Iterator

import numpy as np
import pytest

from negfb_control.errors import InputError

pytestmark = pytest.mark.drake


@pytest.fixture
def taken_port() -> Iterator[int]:
    """A localhost port held by a plain listening socket for the test's duration."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        yield s.getsockname()[1]


def test_make_meshcat_on_a_taken_port_names_it(taken_port):
    from sims.replay import make_meshcat

    with pytest.raises(InputError) as err:
        make_meshcat(taken_port)
    message = str(err.value)
    assert f"port {taken_port}" in message and "already in use" in message and "\n" not in message


def test_a_free_port_still_works():
    from sims.replay import make_meshcat

    mc = make_meshcat(0)
    assert mc.web_url().startswith("http://localhost:") and mc.port() > 0


def test_replay_command_on_a_taken_port_exits_2_and_writes_nothing(taken_port, tmp_path, capsys):
    from negfb import main
    from negfb.wiring import task_scene_path
    from sims.replay import Recording, save_recording

    n = 3
    rec = Recording(
        t=np.linspace(0, 1, n),
        q=np.zeros((n, 9)),
        cube_quat=np.tile([1.0, 0, 0, 0], (n, 1)),
        cube_p=np.zeros((n, 3)),
        p_WT=np.zeros((n, 3)),
        p_WT_ref=np.zeros((n, 3)),
        plan_q=np.zeros((n, 7)),
        plan_times=np.linspace(0, 1, n),
        plan_p=np.zeros((n, 3)),
        contact_point=np.full(3, np.nan),
        outcome={"status": "success"},
        scene=str(task_scene_path("franka_pick_place")),
    )  # a recording names its scene
    path = save_recording(rec, tmp_path / "run.npz")
    html = tmp_path / "replay.html"
    assert main(["replay", str(path), "--html", str(html), "--port", str(taken_port)]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err.startswith("negfb: error:")
        and f"port {taken_port}" in err
        and len(err.splitlines()) == 1
    )
    assert not html.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]


def test_meshcat_listens_on_the_loopback_interface_only():
    """Not only the URL says localhost: the listening socket itself is bound to loopback."""
    psutil = pytest.importorskip("psutil")  # installed with dask.distributed (dev extra)
    from sims.replay import make_meshcat

    mc = make_meshcat(0)
    listening = [
        c.laddr.ip
        for c in psutil.Process().net_connections(kind="inet")
        if c.status == psutil.CONN_LISTEN and c.laddr.port == mc.port()
    ]
    assert listening, "no listening socket found on meshcat's port"
    assert set(listening) <= {"127.0.0.1", "::1"}, listening
