"""PyTorch reference of the project's miniVLA policy (crates/model), for scripts/bench_train.sh.

The same architecture as the Candle model, layer for layer and parameter for parameter (the
parameter count is printed and must equal the Rust benchmark's): a ViT over p x p patches
(linear patch embedding with bias, learned position embeddings, pre-norm blocks with RMSNorm,
fused qkv projection, bidirectional attention, SwiGLU MLP with a fused gate_up projection, final
RMSNorm), a two-layer SiLU MLP projector, and a Llama-style causal decoder (RoPE half-split, the
same blocks) over [image tokens | text | BOA | a0..a5]; the hidden states at BOA + j go through the
final RMSNorm and a 256-way action head. Loss: mean cross-entropy over the 7 action tokens.

Written the idiomatic fast way for eager PyTorch on a CPU: nn.Linear, F.scaled_dot_product_attention,
F.rms_norm, F.silu, F.cross_entropy, torch.optim.AdamW (fused when available), 2 intra-op threads.

Prints `TORCH_RESULT key=value ...` lines that bench_train.sh parses.
"""

import argparse
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

PRESETS = {
    # image, patch, vision width/layers/heads/mlp, LM width/layers/heads/mlp, text vocab, max text
    "tiny": dict(image=64, patch=8, vw=64, vl=2, vh=2, vmlp=128, d=128, layers=4, heads=4, mlp=256, vocab=256, max_text=32),
    "small": dict(image=128, patch=16, vw=128, vl=4, vh=4, vmlp=256, d=256, layers=6, heads=8, mlp=688, vocab=256, max_text=48),
}
N_BINS = 256
ACTION_DIMS = 7
EPS = 1e-5


def rope_tables(head_dim, max_pos, theta=10000.0):
    half = head_dim // 2
    freq = theta ** (-2.0 * torch.arange(half, dtype=torch.float64) / head_dim)
    ang = torch.arange(max_pos, dtype=torch.float64)[:, None] * freq[None, :]
    return ang.cos().float(), ang.sin().float()


def rotate(x, cos, sin):
    """x [B, H, T, hd], cos/sin [T, hd/2] (rotate_half convention)."""
    x1, x2 = x.chunk(2, dim=-1)
    return torch.cat((x1 * cos - x2 * sin, x2 * cos + x1 * sin), dim=-1)


class RmsNorm(nn.Module):
    def __init__(self, dim):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(dim))

    def forward(self, x):
        return F.rms_norm(x, (x.shape[-1],), self.weight, EPS)


class Block(nn.Module):
    def __init__(self, w, heads, mlp, causal):
        super().__init__()
        self.heads, self.causal = heads, causal
        self.input_layernorm = RmsNorm(w)
        self.qkv_proj = nn.Linear(w, 3 * w, bias=False)
        self.o_proj = nn.Linear(w, w, bias=False)
        self.post_attention_layernorm = RmsNorm(w)
        self.gate_up_proj = nn.Linear(w, 2 * mlp, bias=False)
        self.down_proj = nn.Linear(mlp, w, bias=False)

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
        h = x + self.o_proj(ctx.transpose(1, 2).reshape(b, t, -1))
        g, u = self.gate_up_proj(self.post_attention_layernorm(h)).chunk(2, dim=-1)
        return h + self.down_proj(F.silu(g) * u)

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
        p, vw, d = c["patch"], c["vw"], c["d"]
        n = (c["image"] // p) ** 2
        self.patch_embed = nn.Linear(3 * p * p, vw)
        self.pos_embed = nn.Parameter(torch.randn(n, vw) * 0.02)
        self.vision_layers = nn.ModuleList(Block(vw, c["vh"], c["vmlp"], False) for _ in range(c["vl"]))
        self.vision_norm = RmsNorm(vw)
        self.fc1 = nn.Linear(vw, d)
        self.fc2 = nn.Linear(d, d)
        self.embed_tokens = nn.Embedding(c["vocab"] + N_BINS + 1, d)
        self.layers = nn.ModuleList(Block(d, c["heads"], c["mlp"], True) for _ in range(c["layers"]))
        self.norm = RmsNorm(d)
        self.action_head = nn.Linear(d, N_BINS, bias=False)
        for m in self.modules():
            if isinstance(m, (nn.Linear, nn.Embedding)):
                nn.init.normal_(m.weight, std=0.02)
                if getattr(m, "bias", None) is not None:
                    nn.init.zeros_(m.bias)
        max_pos = n + c["max_text"] + 1 + ACTION_DIMS
        self.rope = rope_tables(d // c["heads"], max_pos)

    def prefix(self, images):
        """images [B, 3, H, W] in [0, 1] -> image tokens [B, N, D]."""
        b, _, s, _ = images.shape
        p = self.c["patch"]
        x = images * 2.0 - 1.0
        x = x.reshape(b, 3, s // p, p, s // p, p).permute(0, 2, 4, 1, 3, 5).reshape(b, (s // p) ** 2, 3 * p * p)
        x = self.patch_embed(x) + self.pos_embed
        for layer in self.vision_layers:
            x = layer(x)
        return self.fc2(F.silu(self.fc1(self.vision_norm(x))))

    def loss(self, images, ids, targets, text_len):
        """ids [B, L + 1 + 6] = text | BOA | a0..a5; targets [B, 7]; all texts of length text_len."""
        x = torch.cat((self.prefix(images), self.embed_tokens(ids)), dim=1)
        for layer in self.layers:
            x = layer(x, self.rope)
        start = x.shape[1] - (ids.shape[1] - text_len)  # first BOA row: prefix + text_len
        h = self.norm(x[:, start:start + ACTION_DIMS])
        logits = self.action_head(h).reshape(-1, N_BINS)
        return F.cross_entropy(logits, targets.reshape(-1))

    @torch.inference_mode()
    def predict(self, images, text_ids):
        """Greedy 7-token decoding with a KV cache; text_ids [1, L] (+ BOA appended here)."""
        boa = torch.full((text_ids.shape[0], 1), self.c["vocab"] + N_BINS, dtype=torch.long)
        x = torch.cat((self.prefix(images), self.embed_tokens(torch.cat((text_ids, boa), dim=1))), dim=1)
        cache = []
        for layer in self.layers:
            x = layer(x, self.rope, cache)
        pos = x.shape[1]
        h = x[:, -1:]
        out = []
        for j in range(ACTION_DIMS):
            tok = self.action_head(self.norm(h)).argmax(-1)  # [B, 1]
            out.append(tok)
            if j + 1 == ACTION_DIMS:
                break
            h = self.embed_tokens(tok + self.c["vocab"])
            for layer, kv in zip(self.layers, cache):
                h = layer.decode(h, self.rope, kv, pos)
            pos += 1
        return torch.cat(out, dim=1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("preset", choices=sorted(PRESETS))
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--text-len", type=int, default=16)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--infer-calls", type=int, default=50)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    c = PRESETS[a.preset]
    model = Vla(c)
    n_params = sum(p.numel() for p in model.parameters())
    seq = (c["image"] // c["patch"]) ** 2 + a.text_len + ACTION_DIMS
    print(f"== torch {torch.__version__} {a.preset}: {n_params} parameters, sequence {seq} tokens, "
          f"{torch.get_num_threads()} threads", flush=True)
    print(f"TORCH_RESULT preset={a.preset} params={n_params}", flush=True)

    # Batch-1 greedy decoding, 7 tokens, KV cache.
    model.eval()
    img1 = torch.rand(1, 3, c["image"], c["image"])
    txt1 = torch.randint(2, c["vocab"], (1, a.text_len))
    for _ in range(5):
        model.predict(img1, txt1)
    lat = []
    for _ in range(a.infer_calls):
        t = time.perf_counter()
        model.predict(img1, txt1)
        lat.append((time.perf_counter() - t) * 1e3)
    lat.sort()
    print(f"inference batch 1: median {lat[len(lat) // 2]:.2f} ms, mean {sum(lat) / len(lat):.2f} ms per 7-token action")
    print(f"TORCH_RESULT infer_ms={lat[len(lat) // 2]:.3f}", flush=True)

    # Training, AdamW.
    model.train()
    b = a.batch
    images = torch.rand(b, 3, c["image"], c["image"])
    acts = torch.randint(0, N_BINS, (b, ACTION_DIMS))
    text = torch.randint(2, c["vocab"], (b, a.text_len))
    boa = torch.full((b, 1), c["vocab"] + N_BINS, dtype=torch.long)
    ids = torch.cat((text, boa, acts[:, :ACTION_DIMS - 1] + c["vocab"]), dim=1)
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
        loss = model.loss(images, ids, acts, a.text_len)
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
