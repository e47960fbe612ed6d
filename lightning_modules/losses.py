"""Every loss of the paper as a pure function on tensors (Section 3 and ../shared/DESIGN.md).

Notation: B shapes in a batch, N samples per shape, k handles, S style size, R residual size.
"Successive pairs" are (i, i+1) for i = 0..B-2; the pair functions take the two sides already split,
e.g. `a = x[:-1]`, `b = x[1:]` (see `successive_pairs`).
All reductions are done in float32 so the losses are the same under bf16 autocast.
"""

import torch
import torch.nn.functional as F


def successive_pairs(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """x `(B, ...)` -> (`x[:-1]`, `x[1:]`), both `(B-1, ...)`: the pairs (i, i+1) of L_d and L_ind."""
    return x[:-1], x[1:]


def sample_weights(d: torch.Tensor) -> torch.Tensor:
    """w(d, S) = max_{p in S} |p_d| - |d| for every sample of every set.

    d `(B, N)`: the target distances of one sample set S per row -> weights `(B, N)`, >= 0 (the farthest
    sample of a set gets weight 0). The weights depend on targets only and carry no gradient.
    """
    a = d.detach().float().abs()
    return a.amax(dim=-1, keepdim=True) - a


def clamped_error(pred: torch.Tensor, target: torch.Tensor, clamp: float | None = None) -> torch.Tensor:
    """|pred - target| per sample `(B, N)`, optionally with the one-sided clamp.

    With `clamp = c`: where target > c the prediction only has to reach c (error = relu(c - pred));
    where target < -c, likewise on the negative side (error = relu(pred + c)); where |target| <= c the
    error is the plain |pred - target|. Clamping both sides everywhere (DeepSDF) zeroes the gradient of
    every sample whose prediction left the band, which stalls training at a constant output.
    """
    pred, target = pred.float(), target.float()
    err = (pred - target).abs()
    if clamp is None:
        return err
    c = float(clamp)
    above = F.relu(c - pred)
    below = F.relu(pred + c)
    return torch.where(target > c, above, torch.where(target < -c, below, err))


def weighted_l1(pred: torch.Tensor, target: torch.Tensor, clamp: float | None = None) -> torch.Tensor:
    """sum_p |pred_p - d_p| w(d_p, S) / sum_q w(d_q, S) per row.

    pred, target `(B, N)` -> `(B,)`. A set whose weights are all zero (every |d| equal) falls back to
    the plain mean, where the weighted mean is undefined.
    """
    w = sample_weights(target)
    err = clamped_error(pred, target, clamp)
    total = w.sum(dim=-1)
    weighted = (err * w).sum(dim=-1) / total.clamp_min(1e-12)
    return torch.where(total > 0, weighted, err.mean(dim=-1))


def reconstruction_loss(
    pred_uniform: torch.Tensor,
    target_uniform: torch.Tensor,
    pred_near: torch.Tensor | None = None,
    target_near: torch.Tensor | None = None,
    clamp: float | None = None,
) -> torch.Tensor:
    """L_rec: weighted L1 on the uniform set plus weighted L1 on the near-surface set (each normalised by its
    own weight sum, as the paper's Eq. 5), averaged over the batch. The optional
    one-sided clamp applies to the near-surface set only: the encoders read the uniform samples everywhere
    in the box, so the decoder is supervised everywhere there (a clamped far field would leave L_ind free to
    write handles into far-field values).

    pred_uniform, target_uniform `(B, Nu)`; pred_near, target_near `(B, Ng)` or None -> scalar.
    """
    per_shape = weighted_l1(pred_uniform, target_uniform)
    if pred_near is not None:
        per_shape = per_shape + weighted_l1(pred_near, target_near, clamp)
    return per_shape.mean()


def input_distance(d_a: torch.Tensor, d_b: torch.Tensor) -> torch.Tensor:
    """D_input(a, b) = sum_i |a_i - b_i| (w(a_i, S_a) + w(b_i, S_b)) / (2 N) at shared positions.

    d_a, d_b `(P, N)`: the distances of the two shapes of P pairs at the SAME N positions -> `(P,)`.
    Targets only: no gradient.
    """
    if d_a.shape != d_b.shape:
        raise ValueError(f"input_distance: shapes differ, {tuple(d_a.shape)} vs {tuple(d_b.shape)}")
    a, b = d_a.detach().float(), d_b.detach().float()
    w = sample_weights(a) + sample_weights(b)
    return ((a - b).abs() * w).sum(dim=-1) / (2 * a.shape[-1])


def handle_weights_from_raw(raw: torch.Tensor) -> torch.Tensor:
    """Learned per-handle weights w_k = softplus(raw) `(k,)`, always positive."""
    return F.softplus(raw.float())


def raw_from_handle_weight(value: float) -> float:
    """Inverse of softplus for initialising the raw parameter so that w_k = value (> 0)."""
    if value <= 0:
        raise ValueError(f"handle weight must be > 0, got {value}")
    return float(torch.log(torch.expm1(torch.tensor(float(value), dtype=torch.float64))))


def output_distance(
    style_a: torch.Tensor,
    style_b: torch.Tensor,
    handles_a: torch.Tensor,
    handles_b: torch.Tensor,
    handle_weights: torch.Tensor,
    residual_a: torch.Tensor | None = None,
    residual_b: torch.Tensor | None = None,
) -> torch.Tensor:
    """D_output(a, b) = ||s_a - s_b|| + ||r_a - r_b|| + sum_k w_k ||h_a^k - h_b^k|| (Euclidean norms).

    style `(P, S)`, handles `(P, k, 3)`, handle_weights `(k,)` (positive), residual `(P, R)` or None
    (no residual term) -> `(P,)`.
    """
    out = torch.linalg.vector_norm(style_a.float() - style_b.float(), dim=-1)
    if residual_a is not None and residual_a.shape[-1] > 0:
        out = out + torch.linalg.vector_norm(residual_a.float() - residual_b.float(), dim=-1)
    per_handle = torch.linalg.vector_norm(handles_a.float() - handles_b.float(), dim=-1)  # (P, k)
    return out + (per_handle * handle_weights.float()).sum(dim=-1)


def distance_loss(d_input: torch.Tensor, d_output: torch.Tensor, relative: bool = False) -> torch.Tensor:
    """L_d = sum over pairs of (D_input - D_output)^2. d_input, d_output `(P,)` -> scalar (0 if P = 0).

    relative: each side divided by its mean over the pairs first (D_output's mean with its gradient), so
    only the distances' proportions count, not their scale."""
    d_input, d_output = d_input.float(), d_output.float()
    if relative and d_input.numel() > 0:
        d_input = d_input / d_input.mean().clamp_min(1e-12)
        d_output = d_output / d_output.mean().clamp_min(1e-12)
    return ((d_input - d_output) ** 2).sum()


def independence_loss(
    handles_reencoded: torch.Tensor,
    handles_target: torch.Tensor,
    style_reencoded: torch.Tensor,
    style_target: torch.Tensor,
    style_weight: float = 1.0,
) -> torch.Tensor:
    """L_ind = mean over pairs of ||f_H(g'(h_i, s_{i+1})) - h_i||_2 + style_weight ||f_S(g'(h_{i+1}, s_i)) - s_i||_2
    (the paper: style_weight 1).

    handles_reencoded, handles_target `(P, k, 3)` (flattened to 3k for the norm); style_reencoded,
    style_target `(P, S)` -> scalar (0 if P = 0). The decoding and re-encoding happen in the module.
    """
    if handles_reencoded.shape[0] == 0:
        return handles_reencoded.float().sum() * 0.0
    dh = torch.linalg.vector_norm((handles_reencoded.float() - handles_target.float()).flatten(1), dim=-1)
    ds = torch.linalg.vector_norm(style_reencoded.float() - style_target.float(), dim=-1)
    return (dh + style_weight * ds).mean()


def style_spread(styles: torch.Tensor) -> torch.Tensor:
    """How much the styles `(M, S)` of M >= 2 shapes differ: the standard deviation over the shapes of each
    entry (no Bessel correction), averaged over the entries -> scalar. Near 0: a collapsed style encoder
    (every shape the same style; the decoder then returns the collection's average wherever the handles
    do not say what is there). A diagnostic, not a loss: no gradient."""
    if styles.dim() != 2 or styles.shape[0] < 2:
        raise ValueError(f"style_spread: need styles (M >= 2, S), got {tuple(styles.shape)}")
    return styles.detach().float().std(dim=0, correction=0).mean()


def vector_penalty(v: torch.Tensor) -> torch.Tensor:
    """L_spen / L_rpen = mean over the batch of ||v||_2. v `(B, D)` -> scalar (0 for D = 0)."""
    if v.shape[-1] == 0:
        return v.float().sum() * 0.0
    return torch.linalg.vector_norm(v.float(), dim=-1).mean()


def handle_l2(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Handle encoder losses. pred, target `(B, k, 3)` -> (mean squared Euclidean distance per handle
    (the training loss), mean Euclidean distance per handle (the `handle_l2` metric)), both scalars."""
    sq = ((pred.float() - target.float()) ** 2).sum(dim=-1)
    return sq.mean(), sq.detach().sqrt().mean()
