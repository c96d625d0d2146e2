"""Round trip: machine functions fitted from synthetic logs, loaded by the predictor
(predictor.machine_functions), reproduce each log's collision counts and mean normal impact
velocity per size class within statistical error."""
import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from predictor.machine_functions import load_machine_functions

KINDS = [("straight", "wall"), ("straight", "particle"), ("bend", "wall"), ("bend", "particle")]


@pytest.fixture(scope="module")
def mf(fitted, tmp_path_factory):
    path = tmp_path_factory.mktemp("mf") / "mf.json"
    path.write_text(json.dumps(fitted))
    return load_machine_functions(path)


def _threshold(fitted, case, sk, ck, d_lo):
    for g in fitted["groups"]:
        if (g["case"], g["segment_kind"], g["collision_kind"], g["d_lo_m"]) == (case, sk, ck, d_lo):
            return g["censor_threshold_mps"]
    raise AssertionError(f"no fitted group {case} {sk} {ck} {d_lo}")


def _solids_fraction_ratio(log, sk):
    """The solids fraction of this segment kind's segments over the line mean, from residence.parquet
    and the layout's lengths: particle volume x residence per metre (independent of the fitting code)."""
    meta = json.loads(pq.read_schema(log).metadata[b"attrition"])
    t0, t1 = meta["t_log_start_s"], meta["t_log_end_s"]
    lengths = np.array([g["length_m"] if g["kind"] == "straight" else g["radius_m"] * np.radians(g["deflection_deg"])
                        for g in meta["case"]["layout"]["segments"]])
    res = pd.read_parquet(log.with_name("residence.parquet"))
    dur = (res.t_exit_s.fillna(t1).clip(upper=t1) - res.t_enter_s.clip(lower=t0)).clip(lower=0.0)
    vol = np.bincount(res.segment_index, weights=res.d_m ** 3 * dur, minlength=lengths.size)
    segs = np.unique(res.segment_index[res.segment_kind == sk])
    return (vol[segs].sum() / lengths[segs].sum()) / (vol.sum() / lengths.sum())


def _observed(log, edges, sk, ck, thresholds):
    """Per class: impacts above the threshold (both particles for pp), residence time and the
    normal velocities, straight from the Parquet files (independent of the fitting code)."""
    meta = json.loads(pq.read_schema(log).metadata[b"attrition"])
    t0, t1 = meta["t_log_start_s"], meta["t_log_end_s"]
    ev = pd.read_parquet(log, columns=["t_s", "kind", "segment_kind", "d_i_m", "d_j_m", "vn_mps"])
    ev = ev[(ev.t_s >= t0) & (ev.t_s <= t1) & (ev.kind == ck) & (ev.segment_kind == sk)]
    res = pd.read_parquet(log.with_name("residence.parquet"))
    res = res[res.segment_kind == sk]
    dur = (res.t_exit_s.fillna(t1).clip(upper=t1) - res.t_enter_s.clip(lower=t0)).clip(lower=0.0)
    out = []
    for k in range(len(edges) - 1):
        fast = ev[ev.vn_mps >= thresholds[k]]
        in_i = (fast.d_i_m >= edges[k]) & (fast.d_i_m < edges[k + 1])
        in_j = (fast.d_j_m >= edges[k]) & (fast.d_j_m < edges[k + 1])
        n = int(in_i.sum() + (in_j.sum() if ck == "particle" else 0))
        in_r = (res.d_m >= edges[k]) & (res.d_m < edges[k + 1])
        out.append((n, float(dur[in_r].sum()), fast.vn_mps[in_i].to_numpy(), float(np.sqrt(edges[k] * edges[k + 1]))))
    return meta["u_gas_mps"], out


@pytest.mark.parametrize("sk,ck", KINDS)
def test_predictor_reproduces_counts_and_mean_impact_velocity(fitted, mf, synthetic_logs, sk, ck):
    edges = fitted["size_classes_m"]
    rng = np.random.default_rng(0)
    checked = 0
    for log in synthetic_logs:
        case = json.loads(pq.read_schema(log).metadata[b"attrition"])["case"]["name"]
        thr = [_threshold(fitted, case, sk, ck, edges[k]) for k in range(len(edges) - 1)]
        u, rows = _observed(log, edges, sk, ck, thr)
        for k, (n_obs, exposure_s, v, d) in enumerate(rows):
            # counts: rate * residence time; a pp contact counts for both particles (var = 2 n); pp
            # rates at the reference solids fraction (all cases at 0.004), times the local one's share
            n_pred = float(mf.collision_rate_per_s(sk, ck, d, u)) * exposure_s
            if ck == "particle":
                n_pred *= _solids_fraction_ratio(log, sk)
            var = n_obs * (2.0 if ck == "particle" else 1.0)
            assert abs(n_pred - n_obs) < 4.0 * np.sqrt(var), (log, k, n_pred, n_obs)
            # mean normal impact velocity: predictor sampler vs log
            draw = mf.sample_impact_velocity(rng, sk, ck, np.full(200_000, d), u)
            se = np.sqrt(v.var() / v.size + draw.var() / draw.size)
            assert abs(draw.mean() - v.mean()) < 4.0 * se, (log, k, draw.mean(), v.mean(), se)
            print(f"{case} {sk} {ck} class {k}: counts {n_obs} vs {n_pred:.0f} "
                  f"(z={(n_pred - n_obs) / np.sqrt(var):+.2f}), mean vn {v.mean():.3f} vs {draw.mean():.3f} "
                  f"(z={(draw.mean() - v.mean()) / se:+.2f})")
            checked += 1
    assert checked == 9


def test_predictor_bend_impacts_per_passage_reproduce_the_log(fitted, mf, synthetic_logs):
    edges = fitted["size_classes_m"]
    for log in synthetic_logs:
        meta = json.loads(pq.read_schema(log).metadata[b"attrition"])
        t0, t1, u = meta["t_log_start_s"], meta["t_log_end_s"], meta["u_gas_mps"]
        res = pd.read_parquet(log.with_name("residence.parquet"))
        res = res[(res.segment_kind == "bend") & (res.t_enter_s >= t0) & (res.t_exit_s <= t1)]
        ev = pd.read_parquet(log, columns=["t_s", "kind", "segment_kind", "id_i", "vn_mps"])
        for k in range(len(edges) - 1):
            thr = _threshold(fitted, meta["case"]["name"], "bend", "wall", edges[k])
            r_k = res[(res.d_m >= edges[k]) & (res.d_m < edges[k + 1])]
            e = ev[(ev.kind == "wall") & (ev.segment_kind == "bend") & (ev.vn_mps >= thr)].merge(
                r_k[["id", "t_enter_s", "t_exit_s"]], left_on="id_i", right_on="id")
            n_obs = int(((e.t_s >= e.t_enter_s) & (e.t_s <= e.t_exit_s)).sum())
            d = float(np.sqrt(edges[k] * edges[k + 1]))
            n_pred = float(mf.collisions_per_passage(d, u, 90.0)) * len(r_k)
            assert abs(n_pred - n_obs) < 4.0 * np.sqrt(n_obs), (log, k, n_pred, n_obs)
