"""TOP-ERL's critic: a small causal transformer over a segment's actions (dissertation Sec. 5.4.2, Fig. 5.2).

Tokens: token 0 is a linear embedding (no bias) of the state s_t at the segment start (observation plus time);
tokens 1..L embed the actions a_t..a_{t+L-1}, each the desired (position, velocity) pair (2D,) the ProDMP
commands at (t + j + 1) dt. A learned absolute position table is indexed by [t, t, t+1, ..., t+L-1] (the state
and the first action share step t). Pre-LayerNorm blocks (causal self-attention, MLP n_embd -> 4 n_embd ->
n_embd with GELU), a final LayerNorm and a linear head (no bias) give L+1 outputs:

    out[0] = V(s_t),      out[k] = Q(s_t, a_t, ..., a_{t+k-1}),  k = 1..L       (V_phi, Q_phi of Eq. 5.7)

The causal mask makes out[k] depend on the first k actions only. Initialisation as nanoGPT: weights N(0, 0.02),
biases 0, the residual output projections N(0, 0.02 / sqrt(2 n_layer)).

The blocks hold their parameters in `nn.TransformerEncoderLayer`s (the checkpoints' keys) but their forward is
written out (`_block`), so that two calls skip work the full forward would throw away: `value` runs one token, whose
attention over itself is its value projection (no queries, keys or softmax), and `forward(..., at=k)` gives out[k]
alone, its last block attending and running the MLP for that token only.
"""

from __future__ import annotations

import copy
import math
from typing import TypeVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn

Net = TypeVar("Net", bound=nn.Module)


class TransformerCritic(nn.Module):
    """(states (..., S), starts (...,) step indices, actions (..., L, A)) -> (..., L+1) [V, Q_1..Q_L].

    Args:
        state_dim: S; action_dim: A (2 D); max_steps: size of the position table (steps; larger indices clamp).
        n_layer, n_head, n_embd, dropout: the transformer; layer_norm: False drops all LayerNorms.
    """

    def __init__(self, state_dim: int, action_dim: int, *, max_steps: int = 1024, n_layer: int = 2, n_head: int = 8,
                 n_embd: int = 128, dropout: float = 0.0, layer_norm: bool = True) -> None:
        super().__init__()
        self.max_steps = int(max_steps)
        self.state_embed = nn.Linear(state_dim, n_embd, bias=False)
        self.action_embed = nn.Linear(action_dim, n_embd, bias=False)
        self.position = nn.Embedding(self.max_steps, n_embd)
        self.drop = nn.Dropout(dropout)
        self.blocks = nn.ModuleList()
        for _ in range(n_layer):
            block = nn.TransformerEncoderLayer(n_embd, n_head, 4 * n_embd, dropout, activation="gelu",
                                               batch_first=True, norm_first=True)
            if not layer_norm:
                # torch annotates norm1 / norm2 as LayerNorm; any module of the same shapes serves
                block.norm1, block.norm2 = nn.Identity(), nn.Identity()  # type: ignore[assignment]
            self.blocks.append(block)
        self.final_norm = nn.LayerNorm(n_embd) if layer_norm else nn.Identity()
        self.head = nn.Linear(n_embd, 1, bias=False)
        self._init(n_layer)

    def _init(self, n_layer: int) -> None:
        for m in self.modules():
            if isinstance(m, (nn.Linear, nn.Embedding)):
                nn.init.normal_(m.weight, std=0.02)
                bias = getattr(m, "bias", None)  # an Embedding has none
                if bias is not None:
                    nn.init.zeros_(bias)
            elif isinstance(m, nn.MultiheadAttention):
                nn.init.normal_(m.in_proj_weight, std=0.02)
                nn.init.zeros_(m.in_proj_bias)
        for block in self.blocks:  # residual projections (nanoGPT's c_proj)
            assert isinstance(block, nn.TransformerEncoderLayer)
            for m in (block.self_attn.out_proj, block.linear2):
                nn.init.normal_(m.weight, std=0.02 / math.sqrt(2 * n_layer))

    def embed(self, states: Tensor, starts: Tensor, actions: Tensor) -> Tensor:
        """The input tokens (N, L+1, E) of states (..., S), start steps (...,) and actions (..., L, A): the state's
        token, then one per action, each with the embedding of its time step."""
        length = actions.shape[-2]
        tokens = torch.cat([self.state_embed(states)[..., None, :], self.action_embed(actions)], -2)
        offsets = torch.cat([torch.zeros(1, dtype=torch.long), torch.arange(length)]).to(starts.device)
        positions = (starts[..., None].long() + offsets).clamp_max(self.max_steps - 1)
        return self.drop(tokens + self.position(positions)).reshape(-1, length + 1, tokens.shape[-1])

    def forward(self, states: Tensor, starts: Tensor, actions: Tensor, *, at: Tensor | None = None) -> Tensor:
        """(..., L+1) outputs [V, Q_1..Q_L]; with `at` (...,) token indices, out[at] alone (...,)."""
        lead, length = states.shape[:-1], actions.shape[-2]
        x = self.embed(states, starts, actions)
        query = None if at is None else at.expand(lead).reshape(-1)
        for i, block in enumerate(self.blocks):
            assert isinstance(block, nn.TransformerEncoderLayer)
            x = self._block(block, x, query if i == len(self.blocks) - 1 else None)
        out = self.head(self.final_norm(x)).squeeze(-1)  # (N, L+1), or (N, 1) with `at`
        return out.reshape(*lead, length + 1) if at is None else out.reshape(lead)

    def _block(self, block: nn.TransformerEncoderLayer, x: Tensor, at: Tensor | None) -> Tensor:
        """A pre-LayerNorm block (nn.TransformerEncoderLayer's norm_first forward) on x (N, L+1, E), causal; with
        `at` (N,) the output of token at[n] alone (N, 1, E): keys and values of all tokens, the rest for that one."""
        attn = block.self_attn
        n, tokens, e = x.shape
        w, b = attn.in_proj_weight, attn.in_proj_bias  # [W_q; W_k; W_v] (3E, E)
        heads = lambda y, parts: y.view(n, -1, parts, attn.num_heads, e // attn.num_heads).permute(  # noqa: E731
            2, 0, 3, 1, 4)  # (N, tokens, parts E) -> parts x (N, H, tokens, E / H)
        h = block.norm1(x)
        dropout = attn.dropout if self.training else 0.0
        if tokens == 1 and not dropout:  # attention over the token itself: softmax 1, its value
            y = F.linear(h, w[2 * e:], b[2 * e:])
        elif at is None:
            q, k, v = heads(F.linear(h, w, b), 3)
            y = F.scaled_dot_product_attention(q, k, v, dropout_p=dropout, is_causal=True).transpose(1, 2)
        else:
            k, v = heads(F.linear(h, w[e:], b[e:]), 2)
            x, h = (z[torch.arange(n, device=x.device), at, None] for z in (x, h))  # (N, 1, E): token at[n]
            visible = torch.arange(tokens, device=x.device) <= at[:, None]  # (N, tokens): the keys up to at[n]
            q = heads(F.linear(h, w[:e], b[:e]), 1)[0]
            y = F.scaled_dot_product_attention(q, k, v, attn_mask=visible[:, None, None], dropout_p=dropout
                                               ).transpose(1, 2)
        y = y.reshape(n, -1, e)
        x = x + block.dropout1(attn.out_proj(y))
        return x + block.dropout2(block.linear2(block.dropout(block.activation(block.linear1(block.norm2(x))))))

    def value(self, states: Tensor, starts: Tensor) -> Tensor:
        """V(s) (...,) from the state token alone."""
        return self(states, starts, states.new_zeros(*states.shape[:-1], 0, self.action_embed.in_features))[..., 0]


def target_copy(net: Net) -> Net:
    """A frozen copy of `net` (a Polyak target: of the critic or of the policy)."""
    target = copy.deepcopy(net)
    target.requires_grad_(False)
    return target


@torch.no_grad()
def polyak(target: nn.Module, source: nn.Module, rate: float) -> None:
    """target <- (1 - rate) target + rate source, parameters and buffers alike (float buffers only)."""
    for t, s in zip(target.state_dict().values(), source.state_dict().values()):
        if t.is_floating_point():
            t.lerp_(s, rate)
