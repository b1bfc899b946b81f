"""Benchmarks that print ratios measured in one run (never timed tests).

    python -m actformer.bench train --config ntu120_2p [--cycles 3] [--warmup 1]
      seconds per training cycle (4 D + 1 G steps, batch 64) and samples/s: the straightforward
      reference (fp32, separate real/fake D passes, loop Adam, permute+einsum graph conv) against
      the optimised trainer (one D pass for real+fake, permute-free graph conv with a bmm path for
      few joints, the final conv as one matmul, matmul attention for the I-Former's few persons,
      fused Adam, bf16 autocast with fp32 attention and spectral norm). It also counts each
      cycle's floating-point work and times a large fp32 matmul on the same threads, so it prints
      how fast each cycle computes against what this CPU's matmul reaches, and the most any trainer
      with the same maths could gain over the reference here (`speedup_bound_fp32`).
    python -m actformer.bench infer --model public/models/ID.onnx
      time per sample for onnxruntime (CPU) and PyTorch (B=1 and B=8).
"""
import argparse
import json
import time
import types

import numpy as np
import torch
import torch.nn.functional as F

from .config import load_config
from .discriminator import Discriminator
from .generator import Attention, Generator, motion_to_channels


class _SyntheticFeeder:
    """Random crops of the right shape: the benchmark must not depend on a built dataset."""
    def __init__(self, persons, classes, frames):
        self.persons, self.classes, self.frames = persons, classes, frames
        self.num_windows = 1000

    def sample_batch(self, b, rng):
        x = torch.from_numpy(rng.standard_normal((b, self.persons * 3, 25, self.frames)).astype(np.float32))
        return x, torch.from_numpy(rng.integers(0, self.classes, b))

    def windows_per_class(self):
        return np.ones(self.classes, dtype=np.int64)


def _straightforward_graph_conv(self, x):
    """The first, straightforward NodeGraphConv: [N, V, C, T] permuted to the conv layout and back,
    hop aggregation by einsum. Same maths as the optimised module (checked in tests)."""
    n, v, c, t = x.shape
    x = x.permute(0, 2, 3, 1).contiguous()                      # [N, C, T, V] between layers
    h = self.conv(x.permute(0, 3, 1, 2).reshape(n, v * c, t))
    h = h.view(n, v, self.num_hops, self.out_ch, h.shape[-1])
    a = self.A.view(self.out_nodes, v, self.num_hops).permute(2, 0, 1)
    y = torch.einsum("nvkct,kwv->nctw", h, a)
    return y.permute(0, 3, 1, 2)


def _straightforward_final_conv(self, h):
    """The Conv2d itself on the [B, C, T, V] layout -> [B, T', 512]."""
    return self.final_conv(h.permute(0, 2, 3, 1)).flatten(2).transpose(1, 2)


def straightforward_discriminator(cfg):
    d = Discriminator(cfg)
    for layer in d.layers:
        layer.forward = types.MethodType(_straightforward_graph_conv, layer)
    d._final_conv = types.MethodType(_straightforward_final_conv, d)
    return d


def _straightforward_attention(self, x):
    """Fused attention for every sequence length, in the input's dtype."""
    n, length, d = x.shape
    q, k, v = self.qkv(x).view(n, length, 3, self.num_heads, d // self.num_heads).permute(2, 0, 3, 1, 4)
    return self.proj(F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(n, length, d))


def straightforward_generator(cfg):
    g = Generator(cfg)
    for m in g.modules():
        if isinstance(m, Attention):
            m.forward = types.MethodType(_straightforward_attention, m)
    return g


def reference_cycle(G, D, opt_g, opt_d, feeder, cfg, rng):
    """The straightforward loop: per D step a fresh G call, real and fake through D separately,
    fp32, oneDNN's convolutions and PyTorch's fused attention as they come."""
    m, t = cfg.model, cfg.train
    b = t.batch_size
    for _ in range(t.d_steps):
        x, y = feeder.sample_batch(b, rng)
        with torch.no_grad():
            fake = motion_to_channels(G(y, torch.randn(b, m.latent_size, m.frames)))
        loss = F.relu(1 - D(x, y)).mean() + F.relu(1 + D(fake, y)).mean()
        opt_d.zero_grad()
        loss.backward()
        opt_d.step()
    y = torch.randint(0, m.num_classes, (b,))
    loss_g = -D(motion_to_channels(G(y, torch.randn(b, m.latent_size, m.frames))), y).mean()
    opt_g.zero_grad()
    loss_g.backward()
    opt_g.step()


def conv_backward_flops(grad_out_shape, x_shape, w_shape, bias, stride, padding, dilation, transposed,
                        output_padding, groups, output_mask, **kwargs):
    """Multiply-adds x 2 of a convolution's backward, grouped convolutions included: the input
    gradient and the weight gradient each cost what the forward costs. (PyTorch's own formula
    counts a grouped conv's weight gradient as if the conv were dense: ~25x too much for the
    discriminator's per-joint convs.)"""
    from torch.utils.flop_counter import conv_flop_count
    forward = conv_flop_count(x_shape, w_shape, grad_out_shape, transposed)
    return forward * (int(output_mask[0]) + int(output_mask[1]))


def count_flops(fn):
    """Floating-point operations of one call of fn (matmuls, convolutions, attention)."""
    from torch.utils.flop_counter import FlopCounterMode
    with FlopCounterMode(display=False, custom_mapping={torch.ops.aten.convolution_backward: conv_backward_flops}) as fc:
        fn()
    return fc.get_total_flops()


def matmul_rate(n=1024, repeats=10):
    """fp32 FLOP/s of an n x n matmul on the current threads: what this CPU's best kernel reaches."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    for _ in range(2):
        a @ b
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * n ** 3 * repeats / (time.perf_counter() - start)


def bench_train(args):
    from .train import Trainer
    cfg = load_config(args.config)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.batch_size:
        cfg.train.batch_size = args.batch_size
    m, t = cfg.model, cfg.train
    feeder = _SyntheticFeeder(m.persons, m.num_classes, m.frames)
    rng = np.random.default_rng(0)

    def timed(fn):
        for _ in range(args.warmup):
            fn()
        start = time.perf_counter()
        for _ in range(args.cycles):
            fn()
        return (time.perf_counter() - start) / args.cycles

    results = {}
    torch.manual_seed(0)
    G, D = straightforward_generator(m), straightforward_discriminator(m)
    og = torch.optim.Adam(G.parameters(), t.lr_g, betas=tuple(t.betas))
    od = torch.optim.Adam(D.parameters(), t.lr_d, betas=tuple(t.betas))
    reference = lambda: reference_cycle(G, D, og, od, feeder, cfg, rng)  # noqa: E731
    results["reference_fp32"] = timed(reference)
    flops = {"reference_fp32": count_flops(reference)}
    for bf16 in ([False, True] if not args.no_bf16 else [False]):
        cfg.train.bf16 = bf16
        ds = types.SimpleNamespace(persons=m.persons, num_classes=m.num_classes, class_names=[str(i) for i in range(m.num_classes)],
                                   path="synthetic", sha256="", limb_lengths=np.zeros(25), meta={}, name="synthetic")
        from . import train as train_mod  # the trainer reads the synthetic crops
        real_feeder = train_mod.Feeder
        train_mod.Feeder = lambda *a, **k: feeder
        try:
            tr = Trainer(cfg, ds, "/tmp/actformer-bench")
        finally:
            train_mod.Feeder = real_feeder
        name = "optimised_bf16" if bf16 else "optimised_fp32"
        results[name] = timed(tr.cycle)
        flops[name] = count_flops(tr.cycle)
    rate = matmul_rate()
    samples = t.batch_size * (t.d_steps + 1)
    ref = results["reference_fp32"]
    out = {"config": cfg.name, "batch": t.batch_size, "d_steps": t.d_steps, "threads": torch.get_num_threads(),
           "seconds_per_cycle": {k: round(v, 3) for k, v in results.items()},
           "samples_per_s": {k: round(samples / v, 1) for k, v in results.items()},
           "speedup_vs_reference": {k: round(ref / v, 2) for k, v in results.items()},
           "gflop_per_cycle": {k: round(v / 1e9, 1) for k, v in flops.items()},
           "gflop_per_s": {k: round(flops[k] / v / 1e9, 1) for k, v in results.items()},
           "matmul_gflop_per_s": round(rate / 1e9, 1),
           # every flop of the optimised cycle at the matmul's rate, nothing else costing time
           "speedup_bound_fp32": round(ref / (flops["optimised_fp32"] / rate), 2)}
    print(json.dumps(out, indent=1))


def bench_infer(args):
    """Time per sample at B=1 and B=8: onnxruntime (Python, CPU) on the exported file (and its fp16
    variant when there is one) against the PyTorch generator, same thread count, one run."""
    import os

    import onnxruntime as ort

    from .sampling import load_sampler
    threads = args.threads or torch.get_num_threads()
    torch.set_num_threads(threads)
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    sampler = load_sampler(args.model)
    files = {"onnxruntime": args.model}
    if sampler.meta.get("onnx_fp16"):  # listed by the export only when within 1 mm of fp32
        files["onnxruntime_fp16"] = os.path.join(os.path.dirname(args.model), sampler.meta["onnx_fp16"]["file"])
    sessions = {name: ort.InferenceSession(f, so, providers=["CPUExecutionProvider"]) for name, f in files.items()}
    out = {"model": args.model, "threads": threads}
    out.update({f"{name}_bytes": os.path.getsize(f) for name, f in files.items()})
    torch_model = load_sampler(args.checkpoint).torch_model()
    for b in (1, 8):
        cls = np.zeros(b, dtype=np.int64)
        noise = np.random.default_rng(0).standard_normal((b, sampler.latent_size, sampler.frames)).astype(np.float32)
        runs = {name: (lambda s=sess: s.run(None, {"class_id": cls, "noise": noise})) for name, sess in sessions.items()}
        def run_torch():
            with torch.no_grad():
                torch_model(torch.from_numpy(cls), torch.from_numpy(noise))
        runs["pytorch"] = run_torch
        for name, fn in runs.items():
            fn()
            n = max(3, args.cycles * 3)
            start = time.perf_counter()
            for _ in range(n):
                fn()
            out[f"{name}_ms_per_sample_B{b}"] = round((time.perf_counter() - start) / n / b * 1000, 3)
        out[f"pytorch_over_onnxruntime_B{b}"] = round(out[f"pytorch_ms_per_sample_B{b}"] / out[f"onnxruntime_ms_per_sample_B{b}"], 2)
    print(json.dumps(out, indent=1))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    tr = sub.add_parser("train")
    tr.add_argument("--config", required=True)
    tr.add_argument("--cycles", type=int, default=3)
    tr.add_argument("--warmup", type=int, default=1)
    tr.add_argument("--threads", type=int, default=0)
    tr.add_argument("--no-bf16", action="store_true")
    tr.add_argument("--batch-size", type=int, default=0, help="instead of the config's (the paper's 64)")
    inf = sub.add_parser("infer")
    inf.add_argument("--model", required=True)
    inf.add_argument("--checkpoint", required=True, help="the training checkpoint the ONNX was exported from")
    inf.add_argument("--cycles", type=int, default=5)
    inf.add_argument("--threads", type=int, default=0)
    args = ap.parse_args(argv)
    bench_train(args) if args.what == "train" else bench_infer(args)


if __name__ == "__main__":
    main()
