"""onnxruntime side of phantom_policy's parity test and benchmark.

Reads a JSON manifest written by the Rust side (policy/tests/onnxruntime_parity.rs,
policy/benches/policy.rs): per case, the model files, the variant, the inputs (raw little-endian
f32 files) and, for parity, tract's outputs. Runs the same pipeline with onnxruntime, one
observation at a time (batch 1, as on the robot):

  LPC     z = encoder(obs).latent_mean;              a = decoder(z [, a_prev / s]).action
  VQ-LPC  k = argmax encoder(obs).logits;            a = decoder(k [, a_prev / s]).action
  direct  a = policy(obs).actions
  (v, w) = a * s

and prints one JSON object: per case the max |ort - tract| of the command, latent and head, and
the number of codeword choices that differ; in --bench mode the mean wall time per step.
"""
import argparse
import json
import sys
import time

import numpy as np
import onnxruntime as ort


def session(path):
    opts = ort.SessionOptions()
    # One thread: the robot's Pi runs the policy on one core next to the grid builder, and the
    # tract side is single-threaded too.
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    return ort.InferenceSession(path, sess_options=opts, providers=["CPUExecutionProvider"])


class Pipeline:
    def __init__(self, case):
        self.variant = case["variant"]
        self.conditioned = case["conditioned"]
        self.scale = np.asarray(case["action_scale"], dtype=np.float32)
        self.enc = session(case["encoder"])
        self.dec = session(case["decoder"]) if self.variant != "direct" else None

    def step(self, obs, last):
        x = obs.reshape(1, -1)
        if self.variant == "direct":
            (a,) = self.enc.run(["actions"], {"obs": x})
            return a[0] * self.scale, np.zeros(0, np.float32), np.zeros(0, np.float32), -1
        if self.variant == "vq-lpc":
            (logits,) = self.enc.run(["logits"], {"obs": x})
            k = int(np.argmax(logits[0]))  # first maximum, as ONNX ArgMax and the Rust side
            feeds = {"code_index": np.array([k], dtype=np.int64)}
            outs = ["action", "codeword"]
            head = logits[0]
        else:
            (z,) = self.enc.run(["latent_mean"], {"obs": x})
            feeds = {"latent": z}
            outs = ["action"]
            head = z[0]
            k = -1
        if self.conditioned:
            feeds["last_action"] = (last / self.scale).astype(np.float32).reshape(1, 2)
        res = self.dec.run(outs, feeds)
        a = res[0][0]
        latent = res[1][0] if self.variant == "vq-lpc" else head
        return a * self.scale, latent, head, k


def load(path, n):
    return np.fromfile(path, dtype="<f4").reshape(n, -1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("manifest")
    ap.add_argument("--bench", action="store_true", help="time the pipeline instead of comparing")
    args = ap.parse_args()
    with open(args.manifest) as f:
        manifest = json.load(f)
    result = {"onnxruntime": ort.__version__, "cases": {}}
    for case in manifest["cases"]:
        n = case["n"]
        obs = load(case["obs"], n)
        last = load(case["last_action"], n)
        p = Pipeline(case)
        if args.bench:
            for i in range(min(n, 50)):  # warm-up
                p.step(obs[i % n], last[i % n])
            iters = case["iters"]
            t0 = time.perf_counter()
            for i in range(iters):
                p.step(obs[i % n], last[i % n])
            dt = time.perf_counter() - t0
            result["cases"][case["name"]] = {"mean_step_us": dt / iters * 1e6, "iters": iters}
            continue
        cmd = load(case["tract_cmd"], n)
        lat = load(case["tract_latent"], n) if case["latent_dim"] else np.zeros((n, 0), np.float32)
        head = load(case["tract_head"], n) if case["head_dim"] else np.zeros((n, 0), np.float32)
        d_cmd = d_lat = d_head = 0.0
        idx_diff = 0
        for i in range(n):
            c, z, h, k = p.step(obs[i], last[i])
            d_cmd = max(d_cmd, float(np.max(np.abs(c - cmd[i]))))
            if z.size:
                d_lat = max(d_lat, float(np.max(np.abs(z - lat[i]))))
            if h.size:
                d_head = max(d_head, float(np.max(np.abs(h - head[i]))))
            if case["variant"] == "vq-lpc" and k != int(case["tract_index"][i]):
                idx_diff += 1
        result["cases"][case["name"]] = {
            "n": n,
            "max_abs_cmd": d_cmd,
            "max_abs_latent": d_lat,
            "max_abs_head": d_head,
            "index_mismatches": idx_diff,
        }
    json.dump(result, sys.stdout)
    print()


if __name__ == "__main__":
    main()
