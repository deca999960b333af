"""Data collection on the simulator core and training of the LSTM inverse model (no ROS).

    trainer lstm --samples 20000 --out runs --name lstm     # runs/lstm/model, runs/lstm/samples_bag

``collect`` drives ``finger_sim.FingerSim`` (default ``FingerConfig``) in process with pressure
sequences built in *pressure* space from random segments (steps, ramps, random walks, chirps),
nothing like the test trajectory's cosine segments in angle space, in episodes of 400 steps that
each start from the finger at rest; it records (θ_t, θ_{t+1}, u_t), u_t being the pressure applied
from t to t+1. ``fit`` trains ``InverseModel`` on whole episodes with truncated BPTT (the hidden
state is carried, detached, from one window to the next within an episode, as it is carried at
run time), Adam, MSE on the normalised u, a validation split by episode and early stopping.

Closed-loop augmentation. In training data the θ_{t+1} of one input always equals the θ_t of the
next, so a model may take θ_t from its memory instead of its input; in closed loop the two differ
(the reference is fed, the measurement comes back). ``fit`` therefore perturbs θ_{t+1} at a random
half of the steps (N(0, 0.02 rad)) and leaves those steps out of the loss: the clean steps must
read θ_t from their own input. On the test trajectory this halves the closed-loop error on the
feasible segments (measured: 0.06 -> 0.02 deg on the slow sine) and does not hurt the validation loss.
"""
from __future__ import annotations

import copy
import datetime as _dt
import math
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from finger_common.settings import check_ranges
from finger_sim.config import PLANTS
from lstm_controller.model import InverseModel, LstmController

DT = 0.05
P_MAX = 10e3
SEGMENT_KINDS = ("steps", "ramps", "random_walk", "chirp")


@dataclass(frozen=True)
class LstmSettings:
    """One LSTM training: the data it collects and how it fits (the paper's section 3.1)."""

    samples: int = field(default=20000, metadata=dict(range=(800, 10**8)))
    """(theta_t, theta_t+1, u_t) samples to collect (at least two episodes: one for validation)."""
    episode_steps: int = field(default=400, metadata=dict(range=(2, 10**6), unit="steps"))
    """steps per episode, each from the finger at rest."""
    seed: int = field(default=0, metadata=dict(range=(0, 2**32 - 1)))
    """the seed of the pressure sequences, the split and the weights."""
    hidden: int = field(default=32, metadata=dict(range=(1, 4096)))
    """LSTM units per layer."""
    layers: int = field(default=2, metadata=dict(range=(1, 16)))
    """stacked LSTM layers."""
    epochs: int = field(default=1000, metadata=dict(range=(1, 10**6)))
    """maximum epochs (early stopping may end sooner)."""
    patience: int = field(default=100, metadata=dict(range=(1, 10**6), unit="epochs"))
    """early stopping: epochs without a better validation loss."""
    window: int = field(default=50, metadata=dict(range=(1, 10**6), unit="steps"))
    """truncated-BPTT window."""
    batch: int = field(default=8, metadata=dict(range=(1, 10**6), unit="episodes"))
    """episodes per minibatch."""
    lr: float = field(default=3e-3, metadata=dict(range=(1e-8, 1.0)))
    """Adam's learning rate (cosine decay to a twentieth)."""
    val_fraction: float = field(default=0.2, metadata=dict(range=(0.01, 0.9)))
    """share of the episodes held out for validation."""
    history_noise: float = field(default=0.02, metadata=dict(range=(0.0, 1.0), unit="rad"))
    """closed-loop augmentation: std of the noise on theta_t+1 at the perturbed steps (0: off)."""
    noise_fraction: float = field(default=0.5, metadata=dict(range=(0.0, 1.0)))
    """share of the steps perturbed (and left out of the loss)."""
    threads: int = field(default=1, metadata=dict(range=(1, 256)))
    """torch threads."""
    evaluate: bool = True
    """track the test trajectory in process after training, for the provenance (never for selection)."""
    plant: str = field(default="physical", metadata=dict(choices=PLANTS))
    """the simulator core the samples come from (linear: faster, not the finger's physics)."""

    def __post_init__(self):
        check_ranges(self)

DATA_DESCRIPTION = (
    "finger_sim.FingerSim with the default FingerConfig (dt 0.05 s, pressure 0..p_max), in process. "
    "Episodes of {episode_steps} steps, each from the finger at rest (reset between episodes), driven by "
    "a pressure sequence made of consecutive random segments of 2-8 s, kind drawn uniformly from: "
    "steps (levels uniform in [0, 25] kPa held 0.2-2 s, raw or first-order smoothed with tau 0.05-0.5 s), "
    "ramps (piecewise linear between uniform levels, knots every 0.3-3 s), "
    "random_walk (Gaussian increments of 0.4-8 % of p_max per step, log-uniform, reflected at 0 and p_max), "
    "chirp (sine in pressure, linear sweep between f0 and f1 log-uniform in [0.05, 3] Hz, amplitude "
    "1-12.5 kPa, offset uniform where it fits). Samples (theta_t, theta_t+1, u_t) with u_t the pressure "
    "applied from t to t+1; numpy.random.default_rng(seed)."
)


# ----------------------------------------------------------------------------- data

@dataclass
class Dataset:
    """Episodes of the finger under pressure sequences: ``theta[e]`` has one more point than ``u[e]``."""

    theta: list[np.ndarray]
    u: list[np.ndarray]
    kinds: list[list[str]] = field(default_factory=list)
    seed: int = 0
    description: str = ""
    dt: float = DT
    p_max: float = P_MAX

    @property
    def n_samples(self) -> int:
        return int(sum(len(u) for u in self.u))

    def stats(self) -> dict:
        th = np.concatenate(self.theta)
        u = np.concatenate(self.u)
        counts = {k: sum(ks.count(k) for ks in self.kinds) for k in SEGMENT_KINDS}
        return {"episodes": len(self.u), "samples": self.n_samples,
                "theta_range_rad": [float(th.min()), float(th.max())],
                "u_range_pa": [float(u.min()), float(u.max())], "u_mean_pa": float(u.mean()),
                "max_step_change_rad": float(max(np.max(np.abs(np.diff(t))) for t in self.theta)),
                "segments": counts}


def _smooth(x: np.ndarray, start: float, tau: float, dt: float) -> np.ndarray:
    a = dt / (tau + dt)
    out = np.empty_like(x)
    y = start
    for i, v in enumerate(x):
        y += a * (v - y)
        out[i] = y
    return out


def _segment(kind: str, rng: np.random.Generator, n: int, p0: float, p_max: float, dt: float) -> np.ndarray:
    if kind == "steps":
        levels = []
        while len(levels) < n:
            levels += [rng.uniform(0.0, p_max)] * int(rng.integers(4, 41))
        x = np.array(levels[:n])
        return _smooth(x, p0, rng.uniform(0.05, 0.5), dt) if rng.random() < 0.5 else x
    if kind == "ramps":
        knots_t, knots_p, t = [0], [p0], 0
        while t < n:
            t += int(rng.integers(6, 61))
            knots_t.append(t)
            knots_p.append(rng.uniform(0.0, p_max))
        return np.interp(np.arange(1, n + 1), knots_t, knots_p)
    if kind == "random_walk":
        sigma = math.exp(rng.uniform(math.log(0.004 * p_max), math.log(0.08 * p_max)))  # 100-2000 Pa at 25 kPa
        x, p = np.empty(n), p0
        for i in range(n):
            p += rng.normal(0.0, sigma)
            p = -p if p < 0 else 2 * p_max - p if p > p_max else p  # reflect
            x[i] = min(max(p, 0.0), p_max)
        return x
    if kind == "chirp":
        f0, f1 = (math.exp(rng.uniform(math.log(0.05), math.log(3.0))) for _ in range(2))
        amp = rng.uniform(0.04 * p_max, 0.5 * p_max)
        off = rng.uniform(amp, p_max - amp)
        t = np.arange(1, n + 1) * dt
        T = n * dt
        phase = 2 * np.pi * (f0 * t + 0.5 * (f1 - f0) * t * t / T) + rng.uniform(0, 2 * np.pi)
        return off + amp * np.sin(phase)
    raise ValueError(f"unknown segment kind {kind!r}")


def pressure_sequence(rng: np.random.Generator, n: int, p_max: float = P_MAX, dt: float = DT):
    """(pressures (n,), segment kinds) for one episode, from rest (p = 0)."""
    parts, kinds, p, total = [], [], 0.0, 0
    while total < n:
        kind = SEGMENT_KINDS[int(rng.integers(len(SEGMENT_KINDS)))]
        seg = _segment(kind, rng, int(rng.integers(40, 161)), p, p_max, dt)
        parts.append(seg)
        kinds.append(kind)
        p, total = float(seg[-1]), total + len(seg)
    return np.clip(np.concatenate(parts)[:n], 0.0, p_max), kinds


def collect(n_samples: int = 20000, seed: int = 0, episode_steps: int = 400, sim=None, log=None) -> Dataset:
    """Drive the simulator core with random pressure sequences; ``n_samples`` (θ_t, θ_t+1, u_t) triples
    in episodes of ``episode_steps`` (the last one shorter if it does not divide)."""
    if n_samples < 2 or episode_steps < 2:
        raise ValueError(f"collect: need n_samples >= 2 and episode_steps >= 2, got {n_samples}, {episode_steps}")
    if sim is None:
        from finger_sim import FingerConfig, FingerSim
        sim = FingerSim(FingerConfig())
    cfg = sim.model.config
    dt, p_max = cfg.solver.dt, cfg.limits.p_max
    rng = np.random.default_rng(seed)
    thetas, us, kinds = [], [], []
    left = n_samples
    t0 = time.perf_counter()
    while left > 0:
        n = min(episode_steps, left)
        u_cmd, ks = pressure_sequence(rng, n, p_max, dt)
        theta = np.empty(n + 1)
        u = np.empty(n)
        theta[0] = sim.reset().tip_angle
        for k in range(n):
            r = sim.step(float(u_cmd[k]))
            u[k] = r.pressure_applied
            theta[k + 1] = r.observation.tip_angle
        thetas.append(theta)
        us.append(u)
        kinds.append(ks)
        left -= n
    if log:
        log(f"collect: {n_samples} samples in {len(us)} episodes, {time.perf_counter() - t0:.1f} s")
    return Dataset(thetas, us, kinds, seed, DATA_DESCRIPTION.format(episode_steps=episode_steps), dt, p_max)


def record_dataset(data: Dataset, folder, topic: str = "/lstm_data/state") -> Path:
    """The samples as a bag a user can replay, plot or re-read (finger_common.sample_bag)."""
    from finger_common.sample_bag import write_episodes

    return write_episodes(folder, data.theta, data.u, data.dt, topic)


# ----------------------------------------------------------------------------- training

def _tensors(data: Dataset, idx) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Padded inputs (E, T, 2) [rad], targets (E, T) [Pa] and mask (E, T) for episodes idx."""
    T = max(len(data.u[i]) for i in idx)
    x = torch.zeros(len(idx), T, 2)
    y = torch.zeros(len(idx), T)
    m = torch.zeros(len(idx), T)
    for j, i in enumerate(idx):
        th, u = data.theta[i], data.u[i]
        n = len(u)
        x[j, :n, 0] = torch.from_numpy(th[:-1]).float()
        x[j, :n, 1] = torch.from_numpy(th[1:]).float()
        y[j, :n] = torch.from_numpy(u).float()
        m[j, :n] = 1.0
    return x, y, m


def _masked_mse(pred, target, mask) -> torch.Tensor:
    return ((pred - target) ** 2 * mask).sum() / mask.sum().clamp(min=1.0)


def _perturb(x, m, sigma, fraction):
    """Closed-loop augmentation: at a random ``fraction`` of the steps, add N(0, sigma) to the
    θ_t+1 input (as the reference differs from the angle then reached) and drop those steps from
    the loss, so the later steps learn to take θ_t from their own first input, not from memory."""
    hit = (torch.rand(m.shape) < fraction).float()
    x = x.clone()
    x[..., 1] += sigma * torch.randn(m.shape) * hit
    return x, m * (1.0 - hit)


@dataclass
class FitResult:
    model: InverseModel
    history: dict

    def __iter__(self):  # model, history = fit(...)
        return iter((self.model, self.history))


def fit(data: Dataset, settings: LstmSettings = LstmSettings(), log=print, log_every: int = 20) -> FitResult:
    """Train an inverse model; returns the model of the best validation epoch and the history
    (per-epoch train/validation MSE on normalised u, best epoch, wall time); ``model, history = fit(...)``.

    Episodes are split by episode (``val_fraction`` held out, drawn with ``seed``); normalisation
    from the training episodes. Minibatches of ``batch`` whole episodes are run in ``window``-step
    chunks, the (h, c) state carried detached from chunk to chunk (truncated BPTT), one Adam step
    per chunk. ``history_noise`` > 0 [rad] is the closed-loop augmentation (see ``_perturb``).
    Validation runs each held-out episode whole from a zero state, unperturbed; training stops
    after ``patience`` epochs without improvement and the best epoch's weights are returned."""
    s = settings
    hidden, layers, epochs, seed, val_fraction, patience = s.hidden, s.layers, s.epochs, s.seed, s.val_fraction, s.patience
    window, batch, lr, history_noise, noise_fraction = s.window, s.batch, s.lr, s.history_noise, s.noise_fraction
    E = len(data.u)
    if E < 2:
        raise ValueError(f"fit: need at least 2 episodes (one for validation), got {E}")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    order = rng.permutation(E)
    n_val = min(E - 1, max(1, int(round(E * val_fraction))))
    val_idx, train_idx = sorted(order[:n_val].tolist()), sorted(order[n_val:].tolist())

    xt, yt, mt = _tensors(data, train_idx)
    xv, yv, mv = _tensors(data, val_idx)
    th = torch.cat([torch.from_numpy(data.theta[i]) for i in train_idx]).float()
    uu = torch.cat([torch.from_numpy(data.u[i]) for i in train_idx]).float()
    th_mean, th_std = float(th.mean()), float(th.std())
    model = InverseModel(hidden, layers, 2, (th_mean, th_mean), (th_std, th_std), float(uu.mean()), float(uu.std()))
    norm_x = lambda x: (x - model.input_mean) / model.input_std  # noqa: E731
    norm_y = lambda y: (y - model.output_mean) / model.output_std  # noqa: E731
    xt, yt, xv, yv = norm_x(xt), norm_y(yt), norm_x(xv), norm_y(yv)

    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, epochs), eta_min=lr / 20)
    hist = {"train": [], "val": [], "best_epoch": 0, "best_val": math.inf, "train_episodes": len(train_idx),
            "val_episodes": len(val_idx), "val_idx": val_idx}
    best_state = copy.deepcopy(model.state_dict())
    t0 = time.perf_counter()
    T = xt.shape[1]
    for epoch in range(1, epochs + 1):
        model.train()
        perm = torch.from_numpy(rng.permutation(len(train_idx)))
        total, weight = 0.0, 0.0
        for b in range(0, len(train_idx), batch):
            sel = perm[b:b + batch]
            xb, yb, mb = xt[sel], yt[sel], mt[sel]
            if history_noise > 0:
                xb, mb = _perturb(xb, mb, history_noise / th_std, noise_fraction)
            state = None
            for s in range(0, T, window):
                mw = mb[:, s:s + window]
                if mw.sum() == 0:
                    break
                pred, state = model(xb[:, s:s + window], state)
                loss = _masked_mse(pred, yb[:, s:s + window], mw)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
                opt.step()
                state = (state[0].detach(), state[1].detach())
                total += loss.item() * float(mw.sum())
                weight += float(mw.sum())
        sched.step()
        model.eval()
        with torch.no_grad():
            val = float(_masked_mse(model(xv)[0], yv, mv))
        train = total / max(weight, 1.0)
        hist["train"].append(train)
        hist["val"].append(val)
        if val < hist["best_val"]:
            hist["best_val"], hist["best_epoch"] = val, epoch
            best_state = copy.deepcopy(model.state_dict())
        stop = epoch - hist["best_epoch"] >= patience
        if log and (epoch == 1 or epoch % log_every == 0 or stop or epoch == epochs):
            log(f"epoch {epoch:4d}/{epochs}  train {train:.3e}  val {val:.3e}  "
                f"best {hist['best_val']:.3e} @ {hist['best_epoch']}  {time.perf_counter() - t0:6.1f} s")
        if stop:
            if log:
                log(f"early stop: no improvement for {patience} epochs")
            break
    hist["epochs_run"] = len(hist["val"])
    hist["wall_s"] = time.perf_counter() - t0
    with torch.no_grad():
        model.load_state_dict(best_state)
        model.eval()
        train_best = float(_masked_mse(model(xt)[0], yt, mt))
    hist["train_at_best"] = train_best
    hist["val_rmse_pa"] = math.sqrt(hist["best_val"]) * float(model.output_std)
    model.metadata = {"dt": data.dt, "p_max": data.p_max}
    return FitResult(model, hist)


# ----------------------------------------------------------------------------- evaluation

def track(controller, trajectory, steps: int = 400, sim=None) -> dict:
    """Run a controller in closed loop with the simulator core, in process, from rest.
    Errors e_k = θ_k − θʳ(k dt) for k = 0 .. steps−1 (as trainer.rl.mean_abs_error_deg)."""
    from finger_sim.reference import preview
    if sim is None:
        from finger_sim import FingerConfig, FingerSim
        sim = FingerSim(FingerConfig())
    dt = sim.model.config.solver.dt
    theta = sim.reset().tip_angle
    state = controller.initial_state()
    thetas, refs, us = np.empty(steps), np.empty(steps), np.empty(steps)
    for k in range(steps):
        pv = preview(trajectory, k * dt, dt, 2)
        thetas[k], refs[k] = theta, pv[0]
        u, state = controller.act(state, theta, pv)
        us[k] = u
        theta = sim.step(u).observation.tip_angle
    err = np.degrees(thetas - refs)
    return {"theta": thetas, "reference": refs, "pressure": us, "error_deg": err,
            "mean_abs_deg": float(np.mean(np.abs(err))), "max_abs_deg": float(np.max(np.abs(err))),
            "mean_abs_after_1s_deg": float(np.mean(np.abs(err[int(round(1.0 / dt)):]))) if steps > 20 else None}


def evaluate(model: InverseModel, steps: int = 400, sim=None) -> dict:
    """Mean and max |e| [deg] on the test trajectory, open and closed loop."""
    from finger_sim.reference import test_trajectory
    out = {}
    for mode in ("open_loop", "closed_loop"):
        r = track(LstmController(model, mode), test_trajectory(), steps, sim)
        out[mode] = {k: round(r[k], 5) for k in ("mean_abs_deg", "max_abs_deg", "mean_abs_after_1s_deg")}
    return out


# ----------------------------------------------------------------------------- one training

def train(settings: LstmSettings, model_folder: Path, bag: Path | None = None, command: str = "") -> dict:
    """Collect, fit and save (``model_folder``: model.pt, model.json with the provenance); the
    samples also as a bag when ``bag`` is given. Returns the provenance."""
    from finger_sim import FingerSim
    from finger_sim.config import plant_config
    from lstm_controller.io import save_model

    a = settings
    torch.set_num_threads(a.threads)
    t_start = time.perf_counter()
    sim = FingerSim(plant_config(a.plant))
    data = collect(a.samples, a.seed, a.episode_steps, sim, log=print)
    t_collect = time.perf_counter() - t_start
    if bag:
        print(f"recorded the samples to {record_dataset(data, bag)}")
    config = {k: v for k, v in asdict(a).items() if k not in ("samples", "seed", "evaluate", "plant")}
    print(f"fit: {config}")
    model, hist = fit(data, a)
    t_total = time.perf_counter() - t_start
    cfg = sim.model.config
    prov = {
        "algorithm": ("LSTM inverse model (paper section 3.1): stacked LSTM + linear head mapping normalised "
                      "(theta_t, theta_t+1) to normalised u_t; Adam, MSE on normalised u_t, truncated BPTT over "
                      f"{a.window}-step windows with the hidden state carried (detached) along each episode, "
                      f"closed-loop augmentation (at {a.noise_fraction:g} of the steps N(0, {a.history_noise:g} rad) "
                      "added to the theta_t+1 input and those steps left out of the loss, so that the model takes "
                      "theta_t from its own input rather than from its memory), cosine learning-rate decay, gradient-norm clip 1, validation split by episode, early "
                      "stopping, the best validation epoch kept"),
        "command": command,
        "seed": a.seed,
        "samples": data.n_samples,
        "episodes": len(data.u),
        "train_episodes": hist["train_episodes"],
        "validation_episodes": hist["val_episodes"],
        "epochs": hist["epochs_run"],
        "best_epoch": hist["best_epoch"],
        "validation_loss": hist["best_val"],
        "validation_loss_note": "MSE of the normalised u_t on the held-out episodes, run whole from a zero state",
        "validation_rmse_pa": hist["val_rmse_pa"],
        "train_loss": hist["train_at_best"],
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "wall_time_s": {"collect": round(t_collect, 1), "fit": round(hist["wall_s"], 1), "total": round(t_total, 1)},
        "machine": f"{platform.machine()}, {torch.get_num_threads()} torch thread(s), torch {torch.__version__}, "
                   f"numpy {np.__version__}, python {platform.python_version()}",
        "data": data.description,
        "data_stats": data.stats(),
        "data_bag": str(bag) if bag else None,
        "simulator": {"model_id": sim.model.id, "dt": cfg.solver.dt, "p_max": cfg.limits.p_max,
                      "mesh_nodes": cfg.mesh_nodes, "law": cfg.material.law},
        "config": config,
    }
    if a.evaluate:
        t = time.perf_counter()
        prov["evaluation"] = {"note": "in-process tracking of finger_sim.reference.test_trajectory(), 400 steps, "
                                      "not used for training or model selection",
                              **evaluate(model, 400, sim)}
        print(f"test trajectory: {prov['evaluation']} ({time.perf_counter() - t:.1f} s)")
    out = save_model(model, model_folder, prov, cfg.solver.dt, cfg.limits.p_max)
    print(f"saved {out} (validation loss {hist['best_val']:.4g} at epoch {hist['best_epoch']}, "
          f"{t_total:.0f} s in all)")
    return prov
