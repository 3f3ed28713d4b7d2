"""Times OpenCV's SIFT compute() at dense grid keypoints on a PGM image.

Usage: opencv_sift.py IMAGE.pgm BIN_SIZE STEP REPS THREADS
Prints: "<descriptors> <median seconds per extraction>".
"""
import statistics
import sys
import time

import cv2


def main():
    path, bin_size, step, reps, threads = sys.argv[1], *map(int, sys.argv[2:6])
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        sys.exit(f"cannot read {path}")
    cv2.setNumThreads(threads)
    h, w = img.shape
    # Same grid as ours: descriptor centres 1.5 bins inside the first bin centre, every STEP px.
    margin = 2.5 * bin_size - 1
    xs = [margin + i * step for i in range(int((w - 1 - 2 * margin) // step) + 1)]
    ys = [margin + j * step for j in range(int((h - 1 - 2 * margin) // step) + 1)]
    # OpenCV's SIFT bin is 3 × (size / 2) pixels wide, so size = 2·bin/3.
    size = 2.0 * bin_size / 3.0
    kps = [cv2.KeyPoint(float(x), float(y), size) for y in ys for x in xs]
    sift = cv2.SIFT_create()
    times = []
    count = 0
    for _ in range(reps):
        t0 = time.perf_counter()
        out, desc = sift.compute(img, kps)
        times.append(time.perf_counter() - t0)
        count = 0 if desc is None else desc.shape[0]
    print(count, statistics.median(times))


if __name__ == "__main__":
    main()
