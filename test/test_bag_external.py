"""The independent bag ../shared/data/continuous_45n (mcap, v9, physics written outside this project):
replay lands within ~1" (Kalman) and ~0.4" (the near-limit estimator) of its truth json."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import yaml

from support import ROOT, run_cli

DATA = Path(os.environ.get("DOV_SHARED_DATA", ROOT.parent / "shared" / "data"))
BAG = DATA / "continuous_45n"
TRUTH = DATA / "continuous_45n.truth.json"

pytestmark = pytest.mark.skipif(not (BAG / "metadata.yaml").is_file() or not TRUTH.is_file(),
                                reason=f"external test bag {BAG} (and its truth json) not present")


@pytest.mark.slow
def test_external_bag_lands_on_its_truth(tmp_path):
    truth = json.loads(TRUTH.read_text())
    # The bag's gravity is Somigliana; 330 s of data: fine alignment from 60 s to the end.
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
        "gravity_model": "somigliana", "coarse_s": 180.0, "fine_s": 270.0, "reuse_s": 120.0}}}))
    out = tmp_path / "ext.json"
    proc = run_cli("replay", BAG, "--params-file", params, "--json", out)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert doc["site"]["latitude_deg"] == truth["lat_deg"] and doc["site"]["source"].startswith("fix")
    assert doc["topics"]["imu"] == "/imu/data_raw" and doc["topics"]["turntable"] == "/turntable/joint_states"
    assert doc["samples"]["used"] > 30000 and doc["samples"]["rejected"] == 0
    est = doc["estimators"]
    kal = est["kalman"]
    assert abs(kal["eta_arcsec"] - truth["eta_arcsec"]) < 1.0, kal
    assert abs(kal["xi_arcsec"] - truth["xi_arcsec"]) < 1.0, kal
    best = doc["dov"]  # the primary (dov_estimator: best) estimator
    assert best["estimator"] != "kalman", "the near-limit estimator should be the primary one"
    assert abs(best["eta_arcsec"] - truth["eta_arcsec"]) < 0.4, best
    assert abs(best["xi_arcsec"] - truth["xi_arcsec"]) < 0.4, best
    # the truth sidecar beside the bag was found and compared
    assert doc["truth"]["eta_arcsec"] == truth["eta_arcsec"]
    assert set(doc["dov_error_arcsec"]) == set(est)
    # the reference attitude of the bag is the truth's
    assert doc["reference_q_xyzw"] == pytest.approx(truth["q_bn_xyzw"], abs=1e-12)
