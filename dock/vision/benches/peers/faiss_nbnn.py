"""Peer for benches/nbnn.rs: faiss IndexFlatL2, one index per class, k=1, 2 threads.

Setup: python3 -m venv target/faiss-venv && target/faiss-venv/bin/pip install faiss-cpu numpy
Usage: faiss_nbnn.py QUERIES CLASSES PER_CLASS DIM
"""
import sys
import time

try:
    import faiss
    import numpy as np
except ImportError as e:
    print(f"faiss: skipped ({e})")
    sys.exit(0)

nq, nc, per, dim = (int(a) for a in sys.argv[1:5])
faiss.omp_set_num_threads(2)
rng = np.random.default_rng(1)


def unit(n):
    v = rng.random((n, dim), dtype=np.float32)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


lib = unit(nc * per)
queries = unit(nq)
indexes = []
for c in range(nc):
    ix = faiss.IndexFlatL2(dim)
    ix.add(lib[c * per:(c + 1) * per])
    indexes.append(ix)
t = time.perf_counter()
for ix in indexes:
    ix.search(queries, 1)
secs = time.perf_counter() - t
print(f"faiss IndexFlatL2 per class: {nq} queries x {nc}x{per} x {dim}-D, 2 threads: "
      f"{secs:.2f} s, {nq / secs:.0f} queries/s")
