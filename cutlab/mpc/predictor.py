"""The model package as the MPC uses it: normalisation, the recurrent state carried over measured
blocks, and the seam the optimizers search through, ``evaluate(candidates, cost) -> costs`` (as
mbrl-lib's model environment scores action sequences): K candidate reference forces rolled through
the network in one batch and rebuilt into absolute positions.

Shapes: ``K`` candidates, ``H`` horizon blocks, ``M`` samples per block. Blocks are as in
:mod:`cutlab.preprocess.blocks`: positions relative to the previous block's last sample, forces as
measured, both normalised with the package's statistics; the input ``v`` of a predicted block is the
candidate reference force (Y, Z), with X the latest measured force (measured-force models, as the
paper deploys the reference force in the measured force's place) or the training mean
(reference-force models: X has no reference force under the MPC).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from cutlab.model.network import DynamicsNet, Hidden
from cutlab.model.package import ModelPackage

#: ``cost(positions (K, H, M, 3) m, u (K, H, 2) N) -> (K,)``
CostFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def _expand(hidden: Hidden, k: int) -> Hidden:
    if hidden is None:
        return None
    if isinstance(hidden, tuple):
        return tuple(h.expand(-1, k, -1).contiguous() for h in hidden)
    return hidden.expand(-1, k, -1).contiguous()


class BlockPredictor:
    """Batched multi-block prediction for the MPC.

    Per MPC step: :meth:`start` with the latest measured block, then any number of :meth:`evaluate`
    (or :meth:`predict`) calls on candidate batches, then :meth:`advance` to carry the recurrent state
    over the measured block.

    Args:
        net: the dynamics network (eval mode).
        package: its ``model.json`` (block size, rate, input kind, stats).
    """

    def __init__(self, net: DynamicsNet, package: ModelPackage):
        self.net = net
        self.package = package
        self.m = package.block_size
        self.rate_hz = package.rate_hz
        self.input_kind = package.input
        stats = package.stats.check("model.json: stats")
        self.mean = torch.tensor(stats.mean(), dtype=torch.float32)
        self.std = torch.tensor(stats.std(), dtype=torch.float32)
        # Positions constant in the training data (X on the rig) are that constant, not a prediction
        # read with the conventional std of 1 m.
        fixed = torch.tensor(stats.constant()[:3])
        self._pos_scale = torch.where(fixed, 0.0, self.std[:3]).repeat(self.m)
        self.hidden: Hidden = None  # the RNN state before the latest measured block
        self._b0_cache: tuple[torch.Tensor, Hidden, tuple] | None = None
        self._step: tuple[torch.Tensor, torch.Tensor, float, torch.Tensor] | None = None
        self.last_positions: torch.Tensor | None = None  # of the latest evaluate/predict call

    def reset(self) -> None:
        self.hidden = None
        self._step = None

    # -- normalisation ---------------------------------------------------------------------------
    def measured_block(self, rel_pos: np.ndarray, force: np.ndarray) -> torch.Tensor:
        """A measured block: relative positions (M, 3) m and forces (M, 3) N -> normalised (M, 6)."""
        x = torch.cat([torch.as_tensor(rel_pos, dtype=torch.float32),
                       torch.as_tensor(force, dtype=torch.float32)], dim=-1)
        return (x - self.mean[:6]) / self.std[:6]

    def start(self, x0: torch.Tensor, force_now: np.ndarray, position_now: np.ndarray) -> None:
        """Begin an MPC step from the latest measured block ``x0`` (normalised, (M, 6)), the latest
        force (3,) N, held over the horizon as the predicted blocks' force channels, and the current
        position (3,) m, which predictions are anchored to."""
        f = torch.as_tensor(force_now, dtype=torch.float32)
        held = ((f - self.mean[3:6]) / self.std[3:6]).expand(self.m, 3)
        x_in = float(force_now[0]) if self.input_kind == "measured_force" else float(self.mean[6])
        x_in_n = float((x_in - self.mean[6]) / self.std[6])
        self._step = (x0, held, x_in_n, torch.as_tensor(position_now, dtype=torch.float32))

    def predict(self, u: torch.Tensor, horizon: int) -> torch.Tensor:
        """Absolute positions (K, H, M, 3) m of candidate reference forces ``u`` (K, H, 2) N (Y, Z);
        forces held over the horizon may be given as one block expanded (``u.stride(1) == 0``), which
        runs the input branch once."""
        if self._step is None:
            raise RuntimeError("start() must be called before predict()")
        x0, held, x_in_n, anchor = self._step
        n = u.shape[0]
        hb = 1 if u.stride(1) == 0 else horizon
        v = torch.empty(n, hb, self.m, 3)
        v[..., 0] = x_in_n
        v[..., 1:] = ((u[:, :hb] - self.mean[7:]) / self.std[7:])[:, :, None, :]
        pos = self.rollout(x0, v.expand(n, horizon, self.m, 3), held, anchor)
        self.last_positions = pos
        return pos

    def evaluate(self, u: torch.Tensor, horizon: int, cost: CostFn) -> torch.Tensor:
        """Costs (K,) of candidates ``u`` (K, H, 2) N: ``cost(predict(u), u)``."""
        return cost(self.predict(u, horizon), u)

    # -- recurrent state -------------------------------------------------------------------------
    def advance(self, state_block: torch.Tensor | None = None) -> None:
        """Feed one measured, normalised block (M, 6) (default: the current step's) through the
        recurrent layers (reusing the rollout's block 0 when it is the block the rollouts started
        from)."""
        if state_block is None:
            if self._step is None:
                raise RuntimeError("start() must be called before advance()")
            state_block = self._step[0]
        if self.net.rnn is not None:
            self.hidden = self._block0(state_block)[1]

    def _block0(self, x0: torch.Tensor) -> tuple[torch.Tensor | None, Hidden, torch.Tensor]:
        """Block 0's recurrent output (1, units) or None, the RNN state after it, and its FC_state
        output (1, state_branch): the same for every candidate, and for every rollout of one MPC
        step (CEM's rounds, MPPI's final check) and the advance after it, so computed once."""
        cached = self._b0_cache
        if cached is not None and cached[0] is x0 and cached[1] is self.hidden:
            return cached[2]
        x = x0.unsqueeze(0)
        rnn_out, hidden = self.net.recur(x, self.hidden)
        out = (rnn_out, hidden, self.net.state_features(x))
        self._b0_cache = (x0, self.hidden, out)
        return out

    # -- rollout ---------------------------------------------------------------------------------
    @torch.inference_mode()
    def rollout(self, x0: torch.Tensor, inputs: torch.Tensor, held_force: torch.Tensor,
                anchor: torch.Tensor) -> torch.Tensor:
        """Predict the absolute positions of K candidates.

        Args:
            x0: the latest measured block, normalised, (M, 6); the RNN state before it is ``hidden``.
            inputs: normalised inputs ``v_1..v_H`` per candidate, (K, H, M, 3). Inputs held over the
                horizon, given as one block expanded (``inputs.stride(1) == 0``), run the input
                branch once instead of ``H`` times.
            held_force: the normalised force channels of predicted blocks, (M, 3) (the latest
                measurement, held).
            anchor: the current absolute position (m), (3,): the last sample of ``x0``.

        Returns:
            (K, H, M, 3) absolute positions (m); NaN where the model produced one.
        """
        net, c, m = self.net, self.net.config, self.m
        k, horizon = inputs.shape[0], inputs.shape[1]
        # Block 0's encoder, recurrent and state branches are the same for every candidate: run
        # them once and broadcast, so the batch pays only for what differs (the input branch).
        rnn_out, hidden, state_out = self._block0(x0)
        rnn_out = None if rnn_out is None else rnn_out.expand(k, -1)
        state_out = state_out.expand(k, -1)
        # FC_out by the slot it reads (RNN | FC_state | FC_input), so that no block concatenates: the
        # input slot's share (with the bias) for every block in one product, or once when held.
        ru = c.rnn_units if net.rnn is not None else 0
        w = net.out.weight
        w_r, w_s, w_i = w[:, :ru].t(), w[:, ru:ru + c.state_branch].t(), w[:, ru + c.state_branch:].t()
        held = horizon == 1 or inputs.stride(1) == 0
        v = inputs[:, :1] if held else inputs
        if net.input_fc is not None:
            pre = torch.addmm(net.out.bias, net.input_fc(v.flatten(-2)).flatten(0, 1), w_i)
            pre = pre.unflatten(0, (k, -1))
        else:
            pre = net.out.bias.expand(k, v.shape[1], -1)

        def head(b: int, r: torch.Tensor | None, s: torch.Tensor) -> torch.Tensor:
            p = torch.addmm(pre[:, 0 if held else b], s, w_s)
            return p if r is None else p.addmm_(r, w_r)

        preds = torch.empty(k, horizon, m * 3)
        preds[:, 0] = p = head(0, rnn_out, state_out)
        if horizon > 1:
            features = self._features(held_force, k)
            recur = self._recurrence(_expand(hidden, k))
            for b in range(1, horizon):
                r_in, s = features(p)
                preds[:, b] = p = head(b, None if r_in is None else recur(r_in), s)
        rel = torch.addcmul(self.mean[:3].repeat(m), preds, self._pos_scale)  # (K, H, M*3), m
        # Each block is relative to the previous block's last sample: anchors by cumulative sums,
        # added to every sample by a (K*H, 3) x (3, 3M) product (a broadcast over M is far slower).
        last = rel[:, :, -3:]
        base = anchor + torch.cumsum(last, dim=1) - last
        tile = torch.eye(3).repeat(1, m)
        return torch.addmm(rel.flatten(0, 1), base.flatten(0, 1), tile).view(k, horizon, m, 3)

    def _features(self, held_force: torch.Tensor, k: int):
        """``p`` (K, M*3), a predicted block's normalised positions -> (the RNN's input or None, the
        FC_state output), its forces the held ones. With the paper's wiring (FC_en and FC_state both
        read the block), the held forces' share of their first layers is a constant bias and the
        two layers are one product."""
        net, c, m = self.net, self.net.config, self.m
        if c.use_latent and c.state_branch_from == "state":
            def split(layer: torch.nn.Linear) -> tuple[torch.Tensor, torch.Tensor]:
                wl = layer.weight.unflatten(1, (m, 6))
                return wl[:, :, :3].flatten(1), layer.bias + wl[:, :, 3:].flatten(1) @ held_force.flatten()

            (we, be), (ws, bs) = split(net.encoder[0]), split(net.state_fc[0])
            w_ps, b_ps = torch.cat([we, ws]).t(), torch.cat([be, bs])
            e, enc2 = c.encoder_hidden, net.encoder[2]

            def fused(p: torch.Tensor) -> tuple[torch.Tensor | None, torch.Tensor]:
                g = torch.addmm(b_ps, p, w_ps).tanh_()
                z = torch.addmm(enc2.bias, g[:, :e], enc2.weight.t()).tanh_() if net.rnn is not None else None
                return z, g[:, e:]

            return fused
        f = held_force.unsqueeze(0).expand(k, -1, -1)

        def general(p: torch.Tensor) -> tuple[torch.Tensor | None, torch.Tensor]:
            x = torch.cat([p.unflatten(-1, (m, 3)), f], dim=-1)
            lat = net.encode(x) if c.use_latent else None
            r_in = None if net.rnn is None else (lat if c.use_latent else x.flatten(-2))
            return r_in, net.state_fc(lat if c.state_branch_from == "latent" else x.flatten(-2))

        return general

    def _recurrence(self, hidden: Hidden):
        """One step of the recurrent layers on a batch, (K, in) -> (K, units), carrying ``hidden``;
        a plain tanh RNN as its cell equations (``nn.RNN`` costs more per call than its products)."""
        rnn = self.net.rnn
        if rnn is None:
            return None
        if isinstance(rnn, nn.RNN) and rnn.nonlinearity == "tanh" and rnn.bias:
            cells = [(getattr(rnn, f"weight_ih_l{i}").t(), getattr(rnn, f"weight_hh_l{i}").t(),
                      getattr(rnn, f"bias_ih_l{i}") + getattr(rnn, f"bias_hh_l{i}"))
                     for i in range(rnn.num_layers)]
            hs = list(hidden.unbind(0))

            def cell(z: torch.Tensor) -> torch.Tensor:
                for i, (wi, wh, b) in enumerate(cells):
                    hs[i] = z = torch.addmm(b, z, wi).addmm_(hs[i], wh).tanh_()
                return z

            return cell
        state = {"h": hidden}

        def module(z: torch.Tensor) -> torch.Tensor:
            y, state["h"] = rnn(z.unsqueeze(1), state["h"])
            return y[:, 0]

        return module
