"""PyTorch reference of the project's miniVLA policy (crates/model), for scripts/bench_train.sh.

The same architecture as the Candle model, layer for layer and parameter for parameter (the
parameter count is printed and must equal the Rust benchmark's `VlaConfig::num_params()`):

- a ViT over p x p patches of the agentview image and, with `use_wrist`, of the wrist image
  (shared weights; linear patch embedding with bias, learned position embeddings, a learned
  per-camera embedding when there are two cameras, pre-norm blocks with RMSNorm, fused qkv
  projection, bidirectional attention, SwiGLU MLP with a fused gate_up projection, final RMSNorm);
- a two-layer SiLU MLP projector to the LM width, and with `use_proprio` one proprioception token
  (a linear layer with bias over the 8 proprio floats);
- a Llama-style causal decoder (RoPE half-split, the same blocks) over
  `[agentview patches | wrist patches? | proprio? | text | BOA | S-1 action positions]`, S = chunk * 7.
  The hidden state at BOA + s (s = 0..S-1) goes through the final RMSNorm and the 256-way action
  head and predicts action token s. With `parallel_decoding` the S-1 positions after BOA are
  learned query embeddings (extra rows of the token embedding, ids text_vocab + 257 + (s-1));
  otherwise they are the teacher-forced previous action tokens (ids text_vocab + token).
  Loss: mean cross-entropy over the S action tokens. Dropout (config `dropout`) on the embedded
  LM sequence and on every residual branch, as in the Candle model.

Batch-1 inference (`predict`): with parallel decoding ONE forward over the whole sequence; when
autoregressive, a prefill through BOA and S-1 greedy steps with a KV cache.

Written the idiomatic fast way for eager PyTorch on a CPU: nn.Linear, F.scaled_dot_product_attention,
F.rms_norm, F.silu, F.cross_entropy, torch.optim.AdamW (fused when available), 2 intra-op threads.

The model comes from a preset name (PRESETS below mirrors crates/model/src/config.rs) or, with
`--config-json`, from a VlaConfig serialised by `bench_model --config-json PRESET` (field names
of VlaConfig; bench_train.sh passes it, so both sides always build the same configuration).

Prints `TORCH_RESULT key=value ...` lines that bench_train.sh parses.
"""

import argparse
import json
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

# Field names as in VlaConfig (crates/model/src/config.rs).
_TINY = dict(
    image_size=64, patch_size=8, vision_width=64, vision_layers=2, vision_heads=2, vision_mlp=128,
    use_wrist=False, use_proprio=False, width=128, layers=4, heads=4, mlp_hidden=256,
    text_vocab_size=256, max_text_len=32, rope_theta=10000.0, norm_eps=1e-5, dropout=0.0,
    chunk=1, parallel_decoding=False,
)
_SMALL = dict(
    _TINY, image_size=128, patch_size=16, vision_width=128, vision_layers=4, vision_heads=4,
    vision_mlp=256, width=256, layers=6, heads=8, mlp_hidden=688, max_text_len=48,
)
PRESETS = {
    "tiny": _TINY,
    "small": _SMALL,
    # the experiment preset: tiny's widths at 128 px / patch 16, wrist + proprio, 8-action chunks
    # decoded in parallel, dropout 0.1
    "libero128": dict(_TINY, image_size=128, patch_size=16, use_wrist=True, use_proprio=True, dropout=0.1,
                      chunk=8, parallel_decoding=True),
}
N_BINS = 256
ACTION_DIM = 7
PROPRIO_DIM = 8
INIT_STD = 0.02


def rope_tables(head_dim, max_pos, theta):
    half = head_dim // 2
    freq = theta ** (-2.0 * torch.arange(half, dtype=torch.float64) / head_dim)
    ang = torch.arange(max_pos, dtype=torch.float64)[:, None] * freq[None, :]
    return ang.cos().float(), ang.sin().float()


def rotate(x, cos, sin):
    """x [B, H, T, hd], cos/sin [T, hd/2] (rotate_half convention)."""
    x1, x2 = x.chunk(2, dim=-1)
    return torch.cat((x1 * cos - x2 * sin, x2 * cos + x1 * sin), dim=-1)


class RmsNorm(nn.Module):
    def __init__(self, dim, eps):
        super().__init__()
        self.eps = eps
        self.weight = nn.Parameter(torch.ones(dim))

    def forward(self, x):
        return F.rms_norm(x, (x.shape[-1],), self.weight, self.eps)


class Block(nn.Module):
    def __init__(self, w, heads, mlp, causal, eps, dropout):
        super().__init__()
        self.heads, self.causal, self.p = heads, causal, dropout
        self.input_layernorm = RmsNorm(w, eps)
        self.qkv_proj = nn.Linear(w, 3 * w, bias=False)
        self.o_proj = nn.Linear(w, w, bias=False)
        self.post_attention_layernorm = RmsNorm(w, eps)
        self.gate_up_proj = nn.Linear(w, 2 * mlp, bias=False)
        self.down_proj = nn.Linear(mlp, w, bias=False)

    def drop(self, x):
        return F.dropout(x, self.p, self.training) if self.p > 0 else x

    def qkv(self, x, rope, start):
        b, t, c = x.shape
        qkv = self.qkv_proj(self.input_layernorm(x)).view(b, t, 3, self.heads, c // self.heads)
        q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)  # each [B, H, T, hd]
        if rope is not None:
            cos, sin = rope[0][start:start + t], rope[1][start:start + t]
            q, k = rotate(q, cos, sin), rotate(k, cos, sin)
        return q, k, v

    def finish(self, x, ctx):
        b, _, t, _ = ctx.shape
        h = x + self.drop(self.o_proj(ctx.transpose(1, 2).reshape(b, t, -1)))
        g, u = self.gate_up_proj(self.post_attention_layernorm(h)).chunk(2, dim=-1)
        return h + self.drop(self.down_proj(F.silu(g) * u))

    def forward(self, x, rope=None, cache=None):
        q, k, v = self.qkv(x, rope, 0)
        if cache is not None:
            cache.append([k, v])
        ctx = F.scaled_dot_product_attention(q, k, v, is_causal=self.causal)
        return self.finish(x, ctx)

    def decode(self, x, rope, kv, pos):
        """One token at position `pos`, appending to this layer's cache `kv`."""
        q, k, v = self.qkv(x, rope, pos)
        kv[0] = torch.cat((kv[0], k), dim=2)
        kv[1] = torch.cat((kv[1], v), dim=2)
        ctx = F.scaled_dot_product_attention(q, kv[0], kv[1])
        return self.finish(x, ctx)


class Vla(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.c = c
        p, vw, d = c["patch_size"], c["vision_width"], c["width"]
        eps, drop = c["norm_eps"], c["dropout"]
        self.n = (c["image_size"] // p) ** 2
        self.cams = 2 if c["use_wrist"] else 1
        self.s = c["chunk"] * ACTION_DIM  # action tokens per sample
        self.tv = c["text_vocab_size"]
        self.parallel = c["parallel_decoding"]
        self.prefix_len = self.n * self.cams + (1 if c["use_proprio"] else 0)
        # vision.*
        self.patch_embed = nn.Linear(3 * p * p, vw)
        self.pos_embed = nn.Parameter(torch.randn(self.n, vw) * INIT_STD)
        self.camera_embed = nn.Parameter(torch.randn(2, vw) * INIT_STD) if c["use_wrist"] else None
        self.vision_layers = nn.ModuleList(
            Block(vw, c["vision_heads"], c["vision_mlp"], False, eps, drop) for _ in range(c["vision_layers"]))
        self.vision_norm = RmsNorm(vw, eps)
        # projector.*, proprio.*
        self.fc1 = nn.Linear(vw, d)
        self.fc2 = nn.Linear(d, d)
        self.proprio = nn.Linear(PROPRIO_DIM, d) if c["use_proprio"] else None
        # lm.*: rows text vocab | 256 action bins | BOA | S-1 query slots (parallel decoding only)
        rows = self.tv + N_BINS + 1 + (self.s - 1 if self.parallel else 0)
        self.embed_tokens = nn.Embedding(rows, d)
        self.layers = nn.ModuleList(
            Block(d, c["heads"], c["mlp_hidden"], True, eps, drop) for _ in range(c["layers"]))
        self.norm = RmsNorm(d, eps)
        self.action_head = nn.Linear(d, N_BINS, bias=False)
        for m in self.modules():
            if isinstance(m, (nn.Linear, nn.Embedding)):
                nn.init.normal_(m.weight, std=INIT_STD)
                if getattr(m, "bias", None) is not None:
                    nn.init.zeros_(m.bias)
        max_pos = self.prefix_len + c["max_text_len"] + self.s
        self.rope = rope_tables(d // c["heads"], max_pos, c["rope_theta"])
        self.boa = self.tv + N_BINS
        # ids of the S-1 positions after BOA with parallel decoding
        self.query_ids = torch.arange(self.boa + 1, self.boa + self.s, dtype=torch.long)

    def prefix(self, images, wrist, proprio):
        """images (+ wrist) [B, 3, H, W] in [0, 1], proprio [B, 8] -> prefix tokens [B, prefix_len, D]."""
        b, _, side, _ = images.shape
        p = self.c["patch_size"]
        x = images if self.camera_embed is None else torch.stack((images, wrist), dim=1).flatten(0, 1)
        x = x * 2.0 - 1.0  # [B * cams, 3, H, W], rows ordered (sample, camera)
        g = side // p
        x = x.reshape(-1, 3, g, p, g, p).permute(0, 2, 4, 1, 3, 5).reshape(-1, g * g, 3 * p * p)
        x = self.patch_embed(x) + self.pos_embed
        if self.camera_embed is not None:
            x = (x.view(b, 2, self.n, -1) + self.camera_embed[None, :, None, :]).flatten(0, 1)
        for layer in self.vision_layers:
            x = layer(x)
        x = self.fc2(F.silu(self.fc1(self.vision_norm(x)))).reshape(b, self.cams * self.n, -1)
        if self.proprio is not None:
            x = torch.cat((x, self.proprio(proprio)[:, None]), dim=1)
        return x

    def embed_lm(self, prefix, ids):
        x = torch.cat((prefix, self.embed_tokens(ids)), dim=1)
        return F.dropout(x, self.c["dropout"], self.training) if self.c["dropout"] > 0 else x

    def after_boa(self, b, acts):
        """Ids of the S-1 positions after BOA: query slots, or the teacher-forced tokens."""
        if self.parallel:
            return self.query_ids.expand(b, -1)
        return acts[:, :self.s - 1] + self.tv

    def loss(self, images, wrist, proprio, text, acts):
        """text [B, L] (all of length L), acts [B, S]; sequence prefix | text | BOA | S-1."""
        b, lt = text.shape
        boa = torch.full((b, 1), self.boa, dtype=torch.long)
        ids = torch.cat((text, boa, self.after_boa(b, acts)), dim=1)
        x = self.embed_lm(self.prefix(images, wrist, proprio), ids)
        for layer in self.layers:
            x = layer(x, self.rope)
        start = self.prefix_len + lt  # the BOA row
        logits = self.action_head(self.norm(x[:, start:start + self.s])).reshape(-1, N_BINS)
        return F.cross_entropy(logits, acts.reshape(-1))

    @torch.inference_mode()
    def predict(self, images, wrist, proprio, text):
        """Greedy chunk prediction, [B, S] action tokens (chunk * 7, in time order)."""
        b, lt = text.shape
        boa = torch.full((b, 1), self.boa, dtype=torch.long)
        start = self.prefix_len + lt
        if self.parallel:  # one forward pass over all S query positions
            ids = torch.cat((text, boa, self.query_ids.expand(b, -1)), dim=1)
            x = self.embed_lm(self.prefix(images, wrist, proprio), ids)
            for layer in self.layers:
                x = layer(x, self.rope)
            return self.action_head(self.norm(x[:, start:])).argmax(-1)
        x = self.embed_lm(self.prefix(images, wrist, proprio), torch.cat((text, boa), dim=1))
        cache = []
        for layer in self.layers:
            x = layer(x, self.rope, cache)
        pos = x.shape[1]
        h = x[:, -1:]
        out = []
        for j in range(self.s):
            tok = self.action_head(self.norm(h)).argmax(-1)  # [B, 1]
            out.append(tok)
            if j + 1 == self.s:
                break
            h = self.embed_tokens(tok + self.tv)
            for layer, kv in zip(self.layers, cache):
                h = layer.decode(h, self.rope, kv, pos)
            pos += 1
        return torch.cat(out, dim=1)


def config(a):
    if a.config_json:
        text = a.config_json
        if not text.lstrip().startswith("{"):
            with open(text) as f:
                text = f.read()
        given = json.loads(text)
        # fused_attention selects a Candle kernel, not an architecture; anything else unknown is new.
        unknown = sorted(set(given) - set(_TINY) - {"fused_attention"})
        if unknown:
            print(f"WARNING: torch_vla.py does not implement the VlaConfig field(s) {unknown}", flush=True)
        missing = sorted(set(_TINY) - set(given))
        if missing:
            print(f"WARNING: the config JSON lacks {missing}; using the tiny preset's values", flush=True)
        return dict(_TINY, **{k: v for k, v in given.items() if k in _TINY})
    return PRESETS[a.preset]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("preset", help=f"a label, and the preset when --config-json is not given: {sorted(PRESETS)}")
    ap.add_argument("--config-json", help="a VlaConfig as JSON text or a file (bench_model --config-json PRESET)")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--text-len", type=int, default=16)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--infer-calls", type=int, default=50)
    a = ap.parse_args()
    if not a.config_json and a.preset not in PRESETS:
        ap.error(f"unknown preset {a.preset!r} (choose from {sorted(PRESETS)} or give --config-json)")
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    c = config(a)
    model = Vla(c)
    n_params = sum(p.numel() for p in model.parameters())
    s = model.s
    seq = model.prefix_len + a.text_len + s
    mode = "parallel" if model.parallel else "autoregressive"
    print(f"== torch {torch.__version__} {a.preset}: {n_params} parameters, sequence {seq} tokens "
          f"(chunk {c['chunk']}, {s} action tokens, {mode}), {torch.get_num_threads()} threads", flush=True)
    print(f"TORCH_RESULT preset={a.preset} params={n_params}", flush=True)

    def inputs(b):
        side = c["image_size"]
        images = torch.rand(b, 3, side, side)
        wrist = torch.rand(b, 3, side, side) if c["use_wrist"] else None
        proprio = torch.randn(b, PROPRIO_DIM) if c["use_proprio"] else None
        text = torch.randint(2, c["text_vocab_size"], (b, a.text_len))
        return images, wrist, proprio, text

    # Batch-1 chunk prediction.
    model.eval()
    one = inputs(1)
    for _ in range(5):
        model.predict(*one)
    lat = []
    for _ in range(a.infer_calls):
        t = time.perf_counter()
        model.predict(*one)
        lat.append((time.perf_counter() - t) * 1e3)
    lat.sort()
    how = "one forward" if model.parallel else f"{s} greedy steps, KV cache"
    print(f"inference batch 1: median {lat[len(lat) // 2]:.2f} ms, mean {sum(lat) / len(lat):.2f} ms "
          f"per chunk of {c['chunk']} action(s) ({how})")
    print(f"TORCH_RESULT infer_ms={lat[len(lat) // 2]:.3f}", flush=True)
    if a.steps == 0:
        return

    # Training, AdamW.
    model.train()
    b = a.batch
    batch = inputs(b)
    acts = torch.randint(0, N_BINS, (b, s))
    # Weight decay on matrices only, like the Candle side (model::AdamW).
    groups = [
        {"params": [p for p in model.parameters() if p.ndim >= 2], "weight_decay": 0.01},
        {"params": [p for p in model.parameters() if p.ndim < 2], "weight_decay": 0.0},
    ]
    try:
        opt = torch.optim.AdamW(groups, lr=1e-4, fused=True)
        kind = "fused"
    except (RuntimeError, TypeError, ValueError):
        opt = torch.optim.AdamW(groups, lr=1e-4)
        kind = "default"

    def step():
        loss = model.loss(*batch, acts)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return loss

    for _ in range(3):
        step()
    cpu0 = time.process_time()
    t0 = time.perf_counter()
    for _ in range(a.steps):
        loss = step()
    total = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    sps = b * a.steps / total
    print(f"training batch {b} (AdamW {kind}): {sps:.1f} samples/s ({1e3 * total / a.steps:.1f} ms/step), "
          f"loss {loss.item():.4f}; {b * a.steps / cpu:.1f} samples per CPU-second")
    print(f"TORCH_RESULT train_sps={sps:.3f} cpu_sps={b * a.steps / cpu:.3f}", flush=True)


if __name__ == "__main__":
    main()
