"""Statistics of an autopilot's state estimate against the simulator's ground truth.

Input rows (receive time first, seconds on this computer's monotonic clock):
- lpn:   t, time_boot_s, x, y, z, vx, vy, vz          (LOCAL_POSITION_NED, the estimate)
- truth: t, lat_deg, lon_deg, alt_m, vn, ve, vd, qw, qx, qy, qz   (HIL_STATE_QUATERNION)
- att:   t, time_boot_s, qw, qx, qy, qz                (ATTITUDE_QUATERNION, the estimate)
- gps:   t, gps_time_s, lat_deg, lon_deg, alt_m, fix, sats   (GPS_RAW_INT)
- ref:   t, x, y, z, vx, vy, vz                         (setpoints sent, NED)
meta: origin (lat, lon, alt of the estimate's local frame), phases {name: [t0, t1]}.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from tests.real_autopilot.truth import px4_geodetic_to_ned as geodetic_to_ned
from tests.real_autopilot.truth import tilt_deg


def correlation_time_s(x: np.ndarray, dt_s: float) -> float:
    """Lag at which the autocorrelation of x (mean removed) first falls below 1/e."""
    x = x - x.mean()
    n = len(x)
    if n < 4 or not np.any(x):
        return float("nan")
    f = np.fft.rfft(x, 2 * n)
    ac = np.fft.irfft(f * np.conj(f))[:n]
    ac /= ac[0]
    below = np.nonzero(ac < 1.0 / math.e)[0]
    return float(below[0] * dt_s) if len(below) else float(n * dt_s)


def psd(x: np.ndarray, fs_hz: float, segment: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """One-sided power spectral density (Welch, Hann, 50 % overlap)."""
    x = x - x.mean()
    segment = min(segment, len(x))
    win = np.hanning(segment)
    step = segment // 2
    acc = np.zeros(segment // 2 + 1)
    count = 0
    for start in range(0, len(x) - segment + 1, step):
        seg = x[start:start + segment] * win
        acc += np.abs(np.fft.rfft(seg)) ** 2
        count += 1
    acc /= max(count, 1) * fs_hz * (win**2).sum()
    acc[1:-1] *= 2
    return np.fft.rfftfreq(segment, 1.0 / fs_hz), acc


def band_fractions(freq, power, edges=(0.0, 0.2, 1.0, 3.0, 10.0, 1e9)) -> list[float]:
    total = power[1:].sum()
    return [float(power[(freq >= lo) & (freq < hi)][freq[(freq >= lo) & (freq < hi)] > 0].sum()
                  / total) for lo, hi in itertools.pairwise(edges)]


def roll_pitch_yaw_deg(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.degrees(np.column_stack([roll, pitch, yaw]))


def high_pass(t: np.ndarray, x: np.ndarray, window_s: float = 1.0) -> np.ndarray:
    """x minus its centred moving average over window_s (removes slow estimator bias)."""
    dt = float(np.median(np.diff(t)))
    k = max(3, round(window_s / dt) | 1)
    pad = np.pad(x, k // 2, mode="edge")
    return x - np.convolve(pad, np.ones(k) / k, mode="valid")


LAGS_S = np.arange(-0.3, 0.6001, 0.005)


def best_lag_s(t, est, t_truth, truth, lags_s: np.ndarray = LAGS_S) -> float:
    """Delay d minimising the RMS of est(t) - truth(t - d), both high-passed so that the
    slow estimator bias does not decide it: positive = the estimate lags the truth."""
    best, best_rms = float("nan"), float("inf")
    est_hp = high_pass(t, est)
    truth_hp = high_pass(t_truth, truth)
    for d in lags_s:
        tr = np.interp(t - d, t_truth, truth_hp)
        ok = (t - d > t_truth[0] + 1) & (t - d < t_truth[-1] - 1)
        if ok.sum() < 10:
            continue
        rms = float(np.sqrt(np.mean((est_hp[ok] - tr[ok]) ** 2)))
        if rms < best_rms:
            best, best_rms = float(d), rms
    return best


def analyse(rows: dict[str, np.ndarray], meta: dict) -> dict:
    out: dict = {}
    lpn, truth = rows["lpn"], rows["truth"]
    origin = meta["origin"]
    t_truth = truth[:, 0]
    truth_pos = geodetic_to_ned(truth[:, 1], truth[:, 2], truth[:, 3], origin)
    truth_vel = truth[:, 4:7]
    t = lpn[:, 0]
    inside = (t > t_truth[0]) & (t < t_truth[-1])
    lpn = lpn[inside]
    t = lpn[:, 0]
    tp = np.column_stack([np.interp(t, t_truth, truth_pos[:, i]) for i in range(3)])
    tv = np.column_stack([np.interp(t, t_truth, truth_vel[:, i]) for i in range(3)])
    ep = lpn[:, 2:5] - tp
    ev = lpn[:, 5:8] - tv
    dt = float(np.median(np.diff(t)))
    fs = 1.0 / dt
    out["sample_dt_s"] = dt
    phases = meta["phases"]
    flight = [phases["takeoff"][1], phases["land"][0]]
    sets = {"ground": phases["ground"], "loiter": phases["loiter"], "flight": flight}
    legs = [n for n in phases if n.startswith("leg_") and not n.endswith("_hold")]
    if legs:
        sets["legs"] = [phases[legs[0]][0], phases[legs[-1]][1]]
    out["sets"] = {}
    for name, (a, b) in sets.items():
        m = (t >= a) & (t <= b)
        if m.sum() < 20:
            continue
        s: dict = {"duration_s": float(b - a), "n": int(m.sum())}
        tm = t[m]
        for label, e in (("pos", ep[m]), ("vel", ev[m])):
            s[label] = {
                "mean": e.mean(0).tolist(),
                "std": e.std(0).tolist(),
                "rms": np.sqrt((e**2).mean(0)).tolist(),
                "max_abs_dev": np.abs(e - e.mean(0)).max(0).tolist(),
                "max_abs_dev_at_s": [float(tm[np.argmax(np.abs(e[:, i] - e[:, i].mean()))] - a)
                                     for i in range(3)],
                "corr_time_s": [correlation_time_s(e[:, i], dt) for i in range(3)],
            }
            bands = []
            peaks = []
            for i in range(3):
                f, p = psd(e[:, i], fs, segment=min(512, int(m.sum()) // 2 * 2))
                bands.append(band_fractions(f, p))
                peaks.append([float(f[j]) for j in np.argsort(p[1:])[::-1][:3] + 1])
            s[label]["band_fraction"] = bands
            s[label]["psd_peaks_hz"] = peaks
        # Drift of the position error over windows: how fast the bias wanders.
        for window_s in (1.0, 5.0, 20.0):
            k = round(window_s / dt)
            if k < len(tm):
                d = ep[m][k:] - ep[m][:-k]
                s.setdefault("pos_err_change_std", {})[f"{window_s:g}s"] = d.std(0).tolist()
        out["sets"][name] = s
    # Delay of the estimate against the truth, over the whole record (moves give signal).
    out["delay_s"] = {
        "vel": [best_lag_s(t, lpn[:, 5 + i], t_truth, truth_vel[:, i]) for i in range(3)],
        "pos": [best_lag_s(t, lpn[:, 2 + i], t_truth, truth_pos[:, i]) for i in range(3)],
    }
    # Attitude: estimate against truth.
    att = rows["att"]
    if len(att) > 10:
        ta = att[:, 0]
        ok = (ta > t_truth[0]) & (ta < t_truth[-1])
        ta = ta[ok]
        rpy_est = roll_pitch_yaw_deg(att[ok, 2:6])
        rpy_true = roll_pitch_yaw_deg(truth[:, 7:11])
        rpy_true_i = np.column_stack([np.interp(ta, t_truth, rpy_true[:, i]) for i in range(3)])
        e_att = (rpy_est - rpy_true_i + 180) % 360 - 180
        m = (ta >= flight[0]) & (ta <= flight[1])
        out["att_err_deg"] = {"mean": e_att[m].mean(0).tolist(), "std": e_att[m].std(0).tolist(),
                              "max_abs": np.abs(e_att[m]).max(0).tolist()}
        out["att_delay_s"] = [best_lag_s(ta, rpy_est[:, i], t_truth, rpy_true[:, i])
                              for i in range(2)]
        out["true_tilt_max_deg"] = {
            name: float(tilt_deg(truth[(t_truth >= a) & (t_truth <= b), 7:11]).max())
            for name, (a, b) in sets.items() if ((t_truth >= a) & (t_truth <= b)).sum()}
    # GPS: its own update rate and error; do estimate-error jumps line up with it?
    gps = rows["gps"]
    if len(gps) > 10:
        # SIH leaves GPS_RAW_INT.time_usec at 0: a new fix is a changed position.
        new = np.concatenate([[True], np.any(np.diff(gps[:, 2:5], axis=0) != 0, axis=1)])
        g = gps[new]
        span = g[-1, 0] - g[0, 0]
        out["gps_rate_hz"] = float((len(g) - 1) / span) if span > 0 else float("nan")
        out["gps_msg_rate_hz"] = float(len(gps) / (gps[-1, 0] - gps[0, 0]))
        gp = geodetic_to_ned(g[:, 2], g[:, 3], g[:, 4], origin)
        gt = np.column_stack([np.interp(g[:, 0], t_truth, truth_pos[:, i]) for i in range(3)])
        eg = gp - gt
        m = (g[:, 0] >= flight[0]) & (g[:, 0] <= flight[1])
        gdt = float(np.median(np.diff(g[:, 0])))
        out["gps_err"] = {"mean": eg[m].mean(0).tolist(), "std": eg[m].std(0).tolist(),
                          "corr_time_s": [correlation_time_s(eg[m, i], gdt) for i in range(3)]}
        # Step of the estimate error from one LOCAL_POSITION_NED to the next, split by
        # whether a GPS fix arrived in between.
        dep = np.abs(np.diff(ep, axis=0))
        arrivals = g[:, 0]
        idx = np.searchsorted(arrivals, t)
        after_fix = np.diff(idx) > 0
        mm = (t[1:] >= flight[0]) & (t[1:] <= flight[1])
        out["pos_err_step_mm"] = {
            "after_gps": (1e3 * dep[mm & after_fix].mean(0)).tolist(),
            "otherwise": (1e3 * dep[mm & ~after_fix].mean(0)).tolist(),
            "after_gps_max": (1e3 * dep[mm & after_fix].max(0)).tolist()
            if (mm & after_fix).any() else None,
        }
        dev = np.abs(np.diff(ev, axis=0))
        out["vel_err_step_mm_s"] = {
            "after_gps": (1e3 * dev[mm & after_fix].mean(0)).tolist(),
            "otherwise": (1e3 * dev[mm & ~after_fix].mean(0)).tolist(),
        }
    # PX4's own position controller on the legs: truth and estimate against the reference.
    ref = rows.get("ref")
    if ref is not None and len(ref) and legs:
        out["px4_tracking"] = {}
        for leg in legs:
            a, b = phases[leg]
            hold = phases.get(leg + "_hold", [b, b])
            for label, (a2, b2) in (("leg", (a, b)), ("leg+hold", (a, hold[1]))):
                m = (t_truth >= a2 + 0.5) & (t_truth <= b2)
                rt = np.column_stack([np.interp(t_truth[m], ref[:, 0], ref[:, 1 + i])
                                      for i in range(3)])
                err_true = truth_pos[m] - rt
                me = (t >= a2 + 0.5) & (t <= b2)
                re = np.column_stack([np.interp(t[me], ref[:, 0], ref[:, 1 + i])
                                      for i in range(3)])
                err_est = lpn[me, 2:5] - re
                out["px4_tracking"][f"{leg} {label}"] = {
                    "true_rmse_mm": (1e3 * np.sqrt((err_true**2).mean(0))).tolist(),
                    "est_rmse_mm": (1e3 * np.sqrt((err_est**2).mean(0))).tolist(),
                    "true_speed_max_m_s": np.abs(truth_vel[m]).max(0).tolist(),
                }
    return out


def _fmt(v, scale=1.0, nd=0) -> str:
    return " / ".join(f"{x * scale:.{nd}f}" for x in v)


def format_report(stats: dict, meta: dict) -> str:
    lines = [f"LOCAL_POSITION_NED sample interval {1e3 * stats['sample_dt_s']:.1f} ms"]
    lines.append("rates unrequested (Hz): " + ", ".join(
        f"{k} {v:.1f}" for k, v in sorted(meta["default_rates_hz"].items())))
    lines.append("rates after SET_MESSAGE_INTERVAL, in loiter (Hz): " + ", ".join(
        f"{k} {v:.1f}" for k, v in sorted(meta["requested_rates_hz"].items())))
    for name, s in stats["sets"].items():
        lines.append(f"\n[{name}] {s['duration_s']:.0f} s, {s['n']} samples; axes N / E / D")
        for label, unit, scale in (("pos", "mm", 1e3), ("vel", "mm/s", 1e3)):
            e = s[label]
            lines.append(f"  {label} error mean {_fmt(e['mean'], scale)} {unit}; "
                         f"std {_fmt(e['std'], scale)}; rms {_fmt(e['rms'], scale)}; "
                         f"max |dev| {_fmt(e['max_abs_dev'], scale)} at "
                         f"{_fmt(e['max_abs_dev_at_s'], 1, 1)} s")
            lines.append(f"    correlation time {_fmt(e['corr_time_s'], 1, 2)} s; "
                         "variance in bands <0.2 / 0.2-1 / 1-3 / 3-10 / >10 Hz: "
                         + "; ".join(_fmt(b, 100) + " %" for b in e["band_fraction"])
                         + "; PSD peaks (Hz) "
                         + "; ".join(_fmt(p, 1, 2) for p in e["psd_peaks_hz"]))
        if "pos_err_change_std" in s:
            lines.append("  pos error change std over " + "; ".join(
                f"{w}: {_fmt(v, 1e3)} mm" for w, v in s["pos_err_change_std"].items()))
    d = stats["delay_s"]
    lines.append(f"\ndelay of estimate vs truth (s): vel {_fmt(d['vel'], 1, 3)}; "
                 f"pos {_fmt(d['pos'], 1, 3)}")
    if "att_err_deg" in stats:
        a = stats["att_err_deg"]
        lines.append(f"attitude error roll/pitch/yaw (deg): mean {_fmt(a['mean'], 1, 2)}; "
                     f"std {_fmt(a['std'], 1, 2)}; max {_fmt(a['max_abs'], 1, 2)}; "
                     f"delay roll/pitch {_fmt(stats['att_delay_s'], 1, 3)} s")
        lines.append("true tilt max (deg): " + ", ".join(
            f"{k} {v:.1f}" for k, v in stats["true_tilt_max_deg"].items()))
    if "gps_rate_hz" in stats:
        lines.append(f"GPS fixes {stats['gps_rate_hz']:.1f} Hz (GPS_RAW_INT messages "
                     f"{stats['gps_msg_rate_hz']:.1f} Hz); GPS error mean "
                     f"{_fmt(stats['gps_err']['mean'], 1e3)} mm, std "
                     f"{_fmt(stats['gps_err']['std'], 1e3)} mm, correlation time "
                     f"{_fmt(stats['gps_err']['corr_time_s'], 1, 2)} s")
        p = stats["pos_err_step_mm"]
        lines.append(f"estimate-error step per sample (mm): after a GPS fix "
                     f"{_fmt(p['after_gps'], 1, 2)}, otherwise {_fmt(p['otherwise'], 1, 2)}"
                     + (f", max after fix {_fmt(p['after_gps_max'], 1, 1)}"
                        if p["after_gps_max"] else ""))
        v = stats["vel_err_step_mm_s"]
        lines.append(f"velocity-error step per sample (mm/s): after a GPS fix "
                     f"{_fmt(v['after_gps'], 1, 1)}, otherwise {_fmt(v['otherwise'], 1, 1)}")
    for name, r in stats.get("px4_tracking", {}).items():
        lines.append(f"PX4 position controller, {name}: RMSE truth-ref "
                     f"{_fmt(r['true_rmse_mm'])} mm, estimate-ref {_fmt(r['est_rmse_mm'])} mm, "
                     f"true speed max {_fmt(r['true_speed_max_m_s'], 1, 2)} m/s")
    return "\n".join(lines)
