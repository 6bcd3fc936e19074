"""A Python client generated from the committed openapi/openapi.json works against a live server.

openapi-python-client generates the client (with openapi/client-config.yaml and the
template override in openapi/client-templates/); uvicorn serves the app in a subprocess on
a free 127.0.0.1 port with a temporary SQLite database (migrated and seeded at start).
The client creates, lists and reads a model, its poles and frequency response, runs a
stability analysis on a seed model, and parses a 404 and a 422 into ErrorResponse.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from app.api.openapi import OPENAPI_PATH
from tests.helpers import exact_poles, lightly_damped
from tests.live import free_port, running_server

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "openapi" / "client-config.yaml"
TEMPLATES = ROOT / "openapi" / "client-templates"


@pytest.fixture(scope="module")
def client_package(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """The generated package ``hilstab_client``, importable for this module's tests."""
    out = tmp_path_factory.mktemp("generated")
    cmd = [sys.executable, "-m", "openapi_python_client", "generate", "--path", str(OPENAPI_PATH),
           "--output-path", str(out / "hilstab_client"), "--meta", "none", "--config", str(CONFIG),
           "--custom-template-path", str(TEMPLATES), "--fail-on-warning"]  # every operation and schema generated
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    sys.path.insert(0, str(out))
    try:
        yield importlib.import_module("hilstab_client")
    finally:
        sys.path.remove(str(out))
        for name in [m for m in sys.modules if m == "hilstab_client" or m.startswith("hilstab_client.")]:
            del sys.modules[name]


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """``http://127.0.0.1:<port>``: uvicorn on a fresh SQLite file, migrated and seeded at start."""
    data = tmp_path_factory.mktemp("server")
    port = free_port()
    env = {**os.environ, "HILSTAB_DATABASE_URL": f"sqlite:///{data / 'hilstab.sqlite3'}",
           "HILSTAB_DATA_DIR": str(data), "HILSTAB_AUTO_UPGRADE": "true", "HILSTAB_SEED_ON_START": "true",
           "HILSTAB_AUTH_MODE": "none", "PYTHONPATH": str(ROOT)}
    argv = [sys.executable, "-m", "uvicorn", "--factory", "app.api.app:create_app", "--host", "127.0.0.1",
            "--port", str(port), "--log-level", "warning"]
    with running_server(argv, port, env, data / "server.log", cwd=ROOT, timeout_s=30) as url:
        yield url


def test_generated_client_against_a_live_server(client_package: Any, server: str) -> None:
    from hilstab_client.api.models import (
        models_create,
        models_frequency_response,
        models_get,
        models_get_poles,
        models_list,
    )
    from hilstab_client.api.stability import stability_model_stability
    from hilstab_client.models import (
        ErrorResponse,
        FrequencyResponseRead,
        FrequencyResponseRequest,
        ModelCreate,
        ModelDetail,
        ModelList,
        ModelSummary,
        PolesRead,
        StabilityRead,
        StabilityRequest,
    )

    api = client_package.Client(base_url=server, timeout=httpx.Timeout(60.0))
    sys_ = lightly_damped(2, seed=3)
    body = ModelCreate.from_dict({"name": "two modes", **sys_.to_dict()})
    created = models_create.sync_detailed(client=api, body=body)
    assert created.status_code == 201 and isinstance(created.parsed, ModelSummary)
    mid = created.parsed.id
    assert created.parsed.n_states == 4

    listed = models_list.sync(client=api, limit=10)
    assert isinstance(listed, ModelList) and listed.total == 4  # three seed models and this one
    assert [m.name for m in listed.items][-1] == "two modes"

    detail = models_get.sync(mid, client=api)
    assert isinstance(detail, ModelDetail)
    # the feedthrough D (Python name d) round-trips next to the generator's own locals
    np.testing.assert_array_equal(np.array(detail.d), sys_.D)
    np.testing.assert_array_equal(np.array(detail.a), sys_.A)
    assert detail.to_dict()["D"] == sys_.D.tolist()

    poles = models_get_poles.sync(mid, client=api)
    assert isinstance(poles, PolesRead) and poles.stable is True
    got = np.sort_complex(np.array([complex(p.real, p.imag) for p in poles.poles]))
    np.testing.assert_allclose(got, np.sort_complex(exact_poles(2, seed=3)), rtol=1e-9)

    w = [100.0, 1000.0, 4000.0]
    frf = models_frequency_response.sync(mid, client=api, body=FrequencyResponseRequest.from_dict({"omega_rad_s": w}))
    assert isinstance(frf, FrequencyResponseRead) and frf.omega_rad_s == w
    ch = frf.channels[0]
    i, o = sys_.inputs.index(ch.input_), sys_.outputs.index(ch.output)  # input_: a builtin name
    G = np.array([sys_.C @ np.linalg.solve(1j * x * np.eye(4) - sys_.A, sys_.B[:, i]) + sys_.D[o, i] for x in w])
    np.testing.assert_allclose(np.array(ch.real) + 1j * np.array(ch.imag), G[:, o], rtol=1e-9)

    # one analysis: b_max of the seed model eq-5.14-fe-reduced, published as about 185 N/mm (eq. 5.15)
    seed = next(m for m in listed.items if m.name == "eq-5.14-fe-reduced")
    stab = stability_model_stability.sync(seed.id, client=api, body=StabilityRequest.from_dict({"envelope_points": 20}))
    assert isinstance(stab, StabilityRead)
    assert stab.b_max_unit == "N/mm" and 180 < stab.b_max < 190
    assert stab.analysis.cached is False and stab.lobes and stab.milling is None

    missing = models_get.sync_detailed(999_999, client=api)
    assert missing.status_code == 404 and isinstance(missing.parsed, ErrorResponse)
    assert missing.parsed.error == "NotFound" and missing.parsed.field == "id"

    bad = models_create.sync_detailed(client=api, body=ModelCreate.from_dict(
        {"name": "bad", "A": [[1.0, 2.0]], "B": [[1.0]], "C": [[1.0]]}))
    assert bad.status_code == 422 and isinstance(bad.parsed, ErrorResponse)
    assert bad.parsed.field == "A" and bad.parsed.detail
    too_big = models_get.sync_detailed(2**31, client=api)
    assert too_big.status_code == 422 and isinstance(too_big.parsed, ErrorResponse)
    assert too_big.parsed.field == "model_id"
