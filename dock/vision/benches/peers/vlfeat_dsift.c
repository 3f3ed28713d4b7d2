/* Times VLFeat's vl_dsift in fast (flat window) mode on a binary PGM image.
 * Usage: vlfeat_dsift IMAGE.pgm BIN_SIZE STEP REPS
 * Prints: "<descriptors> <median seconds per extraction>". */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include <vl/dsift.h>

static float *read_pgm(const char *path, int *w, int *h)
{
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    int maxval = 0;
    if (fscanf(f, "P5 %d %d %d", w, h, &maxval) != 3 || maxval != 255 || fgetc(f) == EOF) {
        fclose(f);
        return NULL;
    }
    size_t n = (size_t)(*w) * (size_t)(*h);
    unsigned char *bytes = malloc(n);
    float *im = malloc(n * sizeof(float));
    if (!bytes || !im || fread(bytes, 1, n, f) != n) {
        free(bytes); free(im); fclose(f);
        return NULL;
    }
    for (size_t i = 0; i < n; i++) im[i] = bytes[i] / 255.0f;
    free(bytes);
    fclose(f);
    return im;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    if (argc != 5) {
        fprintf(stderr, "usage: %s IMAGE.pgm BIN_SIZE STEP REPS\n", argv[0]);
        return 2;
    }
    int w, h;
    float *im = read_pgm(argv[1], &w, &h);
    if (!im) {
        fprintf(stderr, "cannot read binary 8-bit PGM %s\n", argv[1]);
        return 1;
    }
    int bin = atoi(argv[2]), step = atoi(argv[3]), reps = atoi(argv[4]);
    if (bin < 1 || step < 1 || reps < 1 || reps > 1000) {
        fprintf(stderr, "bad arguments\n");
        return 2;
    }
    VlDsiftFilter *dsift = vl_dsift_new_basic(w, h, step, bin);
    vl_dsift_set_flat_window(dsift, 1);
    double *times = malloc(sizeof(double) * reps);
    for (int r = 0; r < reps; r++) {
        struct timespec a, b;
        clock_gettime(CLOCK_MONOTONIC, &a);
        vl_dsift_process(dsift, im);
        clock_gettime(CLOCK_MONOTONIC, &b);
        times[r] = (b.tv_sec - a.tv_sec) + 1e-9 * (b.tv_nsec - a.tv_nsec);
    }
    qsort(times, reps, sizeof(double), cmp_double);
    printf("%d %.9f\n", vl_dsift_get_keypoint_num(dsift), times[reps / 2]);
    free(times);
    vl_dsift_delete(dsift);
    free(im);
    return 0;
}
