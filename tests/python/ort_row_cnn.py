"""onnxruntime side of the row-perception CNN's export test (train/tests/perception_cnn_onnx.rs).

Usage: ort_row_cnn.py MODEL.onnx INPUTS.f32 N OUTPUT_NAME
Reads N observations (raw little-endian f32, one after another), runs each through the model
with onnxruntime at batch 1, and prints one JSON object: the outputs as a list of lists.
"""
import json
import sys

import numpy as np
import onnxruntime as ort


def main():
    model, inputs, n, name = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(model, sess_options=opts, providers=["CPUExecutionProvider"])
    x = np.fromfile(inputs, dtype="<f4").reshape(n, -1)
    outs = [sess.run([name], {"obs": x[i : i + 1]})[0][0].tolist() for i in range(n)]
    json.dump({"outputs": outs, "onnxruntime": ort.__version__}, sys.stdout)
    print()


if __name__ == "__main__":
    main()
