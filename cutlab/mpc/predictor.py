"""The model package as the MPC uses it: normalisation, the recurrent state carried over measured
blocks, and the seam the optimizers search through, ``evaluate(candidates, cost) -> costs`` (as
mbrl-lib's model environment scores action sequences): K candidate reference forces rolled through
the network in one batch and rebuilt into absolute positions.

Shapes: ``K`` candidates, ``H`` horizon blocks, ``M`` samples per block. Blocks are as in
:mod:`cutlab.preprocess.blocking`: positions relative to the previous block's last sample, forces as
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
        self._stacked = _StackedRollout.of(net, self.mean[:3].repeat(self.m), self._pos_scale)

    def reset(self) -> None:
        """Forget the recurrent state, the step and block 0's cache (a new trial, or new weights)."""
        self.hidden = None
        self._step = None
        self._b0_cache = None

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
        held = horizon == 1 or inputs.stride(1) == 0
        if self._stacked is not None:
            rel = self._stacked.run(hidden, state_out, inputs[:, :1] if held else inputs, held_force,
                                    horizon)
            return self._anchored(rel, anchor)
        rnn_out = None if rnn_out is None else rnn_out.expand(k, -1)
        state_out = state_out.expand(k, -1)
        # FC_out by the slot it reads (RNN | FC_state | FC_input), so that no block concatenates: the
        # input slot's share (with the bias) for every block in one product, or once when held.
        ru = c.rnn_units if net.rnn is not None else 0
        w = net.out.weight
        w_r, w_s, w_i = w[:, :ru].t(), w[:, ru:ru + c.state_branch].t(), w[:, ru + c.state_branch:].t()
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
        return self._anchored(rel.permute(1, 2, 0), anchor)

    def _anchored(self, rel: torch.Tensor, anchor: torch.Tensor) -> torch.Tensor:
        """Relative positions ``(H, M*3, K)`` m (any strides) -> absolute positions ``(K, H, M, 3)``
        m (a view of a ``(H, M, 3, K)`` tensor: candidates innermost, so that the anchors broadcast
        over samples at full speed)."""
        m = self.m
        # Each block is relative to the previous block's last sample: anchors by cumulative sums.
        last = rel[:, -3:]
        base = anchor[:, None] + torch.cumsum(last, dim=0) - last  # (H, 3, K)
        return (rel.unflatten(1, (m, 3)) + base[:, None]).permute(3, 0, 1, 2)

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


def _tanh(x: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """``tanh(x)`` into ``out`` as ``2 sigmoid(2x) - 1``, overwriting ``x``: the same function (within
    2e-7 of float64's tanh, against torch.tanh's 3e-8) at about half the cost on the CPU, where
    torch's tanh is its slowest activation (41 % of a K = 1000 plan, profiled)."""
    return torch.sigmoid(x.mul_(2.0), out=out).mul_(2.0).sub_(1.0)


class _StackedRollout:
    """The rollout of the paper's wiring (FC_en and FC_state read the block, a tanh RNN with biases,
    FC_input) without bias copies or concatenations.

    The activations are held transposed, a row per feature and a column per candidate, in one
    buffer with rows of ones beside the slots a layer reads: every layer is one ``mm`` of its
    weights (bias as the first column, zero columns for slots it skips) by a row range of the
    buffer, and its tanh runs on contiguous rows, in place. Rows:
    ``[1 | g_en | 1 | z | h_1 .. h_L | s | i | 1]`` (``g_en``: FC_en's first layer, ``z``: the
    latent, ``h_l``: RNN layer l, ``s``: FC_state, ``i``: FC_input). The predictions, ``(H,
    1 + M*3, K)``, are per block a row of ones (the first layers' input with the block) and the
    normalised block (fed back), de-normalised in one pass at the end. (Computing the metres as
    FC_out's rows a second time, scaled, measured slower: it doubles the largest product.)
    """

    def __init__(self, net: DynamicsNet, mean: torch.Tensor, scale: torch.Tensor):
        self.net, self.mean, self.scale = net, mean, scale
        c = net.config
        e, lat, u, sb = c.encoder_hidden, c.latent_dim, c.rnn_units, c.state_branch
        self.e, self.u, self.sb, self.ib = e, u, sb, c.input_branch
        self.o2 = 1 + e  # the ones row the latent's input ends before and the RNN's begins with
        self.z = self.o2 + 1
        self.h = [self.z + lat + i * u for i in range(c.rnn_layers)]
        self.s = self.h[-1] + u
        self.i = self.s + sb
        self.rows = self.i + self.ib + 1  # the head's ones row last
        self.out = 3 * c.block_size
        self._weights: tuple | None = None
        self._params = list(net.parameters())  # walking the module tree each rollout costs 0.1 ms
        self._buffers: dict[tuple[int, int], tuple[torch.Tensor, torch.Tensor]] = {}

    @classmethod
    def of(cls, net: DynamicsNet, mean: torch.Tensor, scale: torch.Tensor) -> _StackedRollout | None:
        """The stacked rollout for ``net``, or None where its wiring is another one.

        Args:
            mean, scale: (M*3,) the predictions' de-normalisation, ``rel = mean + scale * p`` (m).
        """
        c, rnn = net.config, net.rnn
        paper = (c.use_latent and c.state_branch_from == "state" and net.input_fc is not None
                 and isinstance(rnn, nn.RNN) and rnn.nonlinearity == "tanh" and rnn.bias)
        return cls(net, mean, scale) if paper else None

    def _stacked_weights(self) -> tuple:
        """The layers' stacked weights, rebuilt when a parameter has changed (its ``_version``)."""
        net = self.net
        version = tuple(p._version for p in self._params)
        if self._weights is not None and self._weights[0] == version:
            return self._weights[1]
        m = net.config.block_size
        with torch.no_grad():
            def parts(layer: nn.Linear) -> tuple[torch.Tensor, torch.Tensor]:
                wl = layer.weight.unflatten(1, (m, 6))
                return wl[:, :, :3].flatten(1), wl[:, :, 3:].flatten(1)  # position, force columns

            (we, we_f), (ws, ws_f) = parts(net.encoder[0]), parts(net.state_fc[0])
            # FC_en's and FC_state's first layers as one product; column 0 (their biases plus the
            # held forces' share) is set per rollout.
            first = torch.cat([torch.zeros(self.e + self.sb, 1), torch.cat([we, ws])], dim=1)
            first_force = torch.cat([we_f, ws_f])  # (E + S, M*3)
            first_bias = torch.cat([net.encoder[0].bias, net.state_fc[0].bias])
            enc2 = net.encoder[2]
            latent = torch.cat([enc2.bias[:, None], enc2.weight], dim=1)  # reads [1 | g_en]
            rnn, cells = net.rnn, []
            for layer in range(len(self.h)):
                wi, wh = getattr(rnn, f"weight_ih_l{layer}"), getattr(rnn, f"weight_hh_l{layer}")
                b = (getattr(rnn, f"bias_ih_l{layer}") + getattr(rnn, f"bias_hh_l{layer}"))[:, None]
                # Layer l reads [1 | z | h_1 .. h_l]: zero columns for what lies before its input.
                skip = torch.zeros(self.u, 0 if layer == 0 else self.h[layer - 1] - self.z)
                cells.append(torch.cat([b, skip, wi, wh], dim=1))
            # FC_out reads [h_L | s | i | 1]: its columns are in that slot order already.
            head = torch.cat([net.out.weight, net.out.bias[:, None]], dim=1)
            fc_in = net.input_fc[0]
            weights = (first, first_force, first_bias, latent, cells, head, fc_in.weight, fc_in.bias[:, None])
        self._weights = (version, weights)
        return weights

    def _buffers_for(self, k: int, horizon: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The activation and prediction buffers for K candidates over H blocks, kept per shape (an
        MPC step evaluates its K candidates and, for CEM and MPPI, one more plan)."""
        key = (k, horizon)
        if key not in self._buffers:
            if len(self._buffers) >= 4:  # shapes of an earlier configuration
                self._buffers.clear()
            act = torch.empty(self.rows, k)
            for r in (0, self.o2, self.rows - 1):
                act[r] = 1.0
            preds = torch.empty(horizon, 1 + self.out, k)
            preds[:, 0] = 1.0
            self._buffers[key] = (act, preds)
        return self._buffers[key]

    def run(self, hidden: torch.Tensor, state_out: torch.Tensor, v: torch.Tensor, held_force: torch.Tensor,
            horizon: int) -> torch.Tensor:
        """Relative positions (m) of blocks 1..H, ``(H, M*3, K)``.

        Args:
            hidden: the RNN state after block 0, (layers, 1, units); its last layer is block 0's
                recurrent output.
            state_out: block 0's FC_state output, (1, state_branch).
            v: the inputs (K, H or 1, M, 3): one block when held over the horizon.
            held_force: the predicted blocks' force channels, (M, 3).
        """
        first, first_force, first_bias, latent, cells, head, w_in, b_in = self._stacked_weights()
        k, u, e = v.shape[0], self.u, self.e
        act, preds = self._buffers_for(k, horizon)
        first[:, 0] = torch.addmv(first_bias, first_force, held_force.flatten())
        for layer, h in enumerate(hidden[:, 0]):
            act[self.h[layer]:self.h[layer] + u] = h[:, None]
        s, i = slice(self.s, self.s + self.sb), slice(self.i, self.i + self.ib)
        act[s] = state_out[0, :, None]
        # FC_input for every block (or once, held): (H or 1, I, K).
        v_t = v.flatten(-2).permute(1, 2, 0)
        inputs = torch.matmul(w_in, v_t).add_(b_in).tanh_()
        act[i] = inputs[0]
        top = self.h[-1]
        torch.mm(head, act[top:], out=preds[0, 1:])
        for b in range(1, horizon):
            if inputs.shape[0] > 1:
                act[i] = inputs[b]
            g = torch.mm(first, preds[b - 1])
            _tanh(g[:e], act[1:1 + e])
            _tanh(g[e:], act[s])
            z = act[self.z:self.h[0]]
            _tanh(torch.mm(latent, act[:1 + e]), z)
            for layer, w in enumerate(cells):
                at = self.h[layer]
                _tanh(torch.mm(w, act[self.o2:at + u]), act[at:at + u])
            torch.mm(head, act[top:], out=preds[b, 1:])
        return torch.addcmul(self.mean[:, None], preds[:, 1:], self.scale[:, None])
