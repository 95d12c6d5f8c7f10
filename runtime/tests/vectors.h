/* vectors.h - read Python-generated reference vectors (raw little-endian float64) in C tests. */
#ifndef FLEXBEAM_TEST_VECTORS_H
#define FLEXBEAM_TEST_VECTORS_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "flexbeam_sim.h"

/* Read dir/name into a malloc'ed array of doubles; *count receives the number of doubles. */
static double *read_vectors(const char *dir, const char *name, long *count)
{
    char path[4096];
    FILE *f;
    long bytes;
    double *data;
    snprintf(path, sizeof path, "%s/%s", dir, name);
    f = fopen(path, "rb");
    if (!f) {
        fprintf(stderr, "cannot open %s\n", path);
        exit(2);
    }
    fseek(f, 0, SEEK_END);
    bytes = ftell(f);
    fseek(f, 0, SEEK_SET);
    data = (double *)malloc((size_t)bytes + sizeof(double));
    if (!data || fread(data, 1, (size_t)bytes, f) != (size_t)bytes) {
        fprintf(stderr, "cannot read %s\n", path);
        exit(2);
    }
    fclose(f);
    *count = bytes / (long)sizeof(double);
    return data;
}

/* |a - b| <= rtol * max(|a|, |b|) + atol, and both finite. */
static int close_enough(double a, double b, double rtol, double atol)
{
    double scale = fabs(a) > fabs(b) ? fabs(a) : fabs(b);
    if (!isfinite(a) || !isfinite(b)) {
        return 0;
    }
    return fabs(a - b) <= rtol * scale + atol;
}

#define CHECK(cond, ...)                                                                         \
    do {                                                                                         \
        if (!(cond)) {                                                                           \
            fprintf(stderr, "%s:%d: ", __FILE__, __LINE__);                                      \
            fprintf(stderr, __VA_ARGS__);                                                        \
            fprintf(stderr, "\n");                                                               \
            ++failures;                                                                          \
        }                                                                                        \
    } while (0)

/* Fill the inner-law parameters from the head of inner.bin; returns the index after it. */
static long load_inner_params(const double *v, flexbeam_inner_params *p)
{
    long n = (long)v[0], pos = 3;
    p->n = (int)n;
    p->integrator = (int)v[2];
    p->K = v + pos;
    pos += n;
    p->P = v + pos;
    pos += n * n;
    p->Q = v + pos;
    pos += n * n;
    p->PB = v + pos;
    pos += n;
    p->c1 = v[pos++];
    p->c2 = v[pos++];
    p->c_relax = v[pos++];
    p->epsilon = v[pos++];
    p->sigma_disturbance = v[pos++];
    p->integrator_bound = v[pos++];
    p->integrator_gain = v[pos++];
    p->dt = v[pos++];
    p->input_limit = v[pos++];
    return pos;
}

/* Point a flexbeam_pwa at the arrays of pwa.bin (integer arrays are converted into ints[],
 * which the caller frees); returns the index of the first query. */
static long load_pwa(const double *v, flexbeam_pwa *law, int *ints[6])
{
    const double *dbls[14];
    long lens[14];
    long pos = 3, len, i;
    int k;
    law->n_params = (int)v[0];
    law->tolerance = v[1];
    for (k = 0; k < 6; ++k) {
        len = (long)v[pos++];
        ints[k] = (int *)malloc((size_t)(len + 1) * sizeof(int));
        for (i = 0; i < len; ++i) ints[k][i] = (int)v[pos + i];
        pos += len;
        if (k == 0) law->n_regions = (int)len - 1;
        if (k == 5) law->n_leaf_items = (int)len;
    }
    for (k = 0; k < 14; ++k) {
        len = (long)v[pos++];
        lens[k] = len;
        dbls[k] = v + pos;
        pos += len;
    }
    law->row_start = ints[0];
    law->horizon = ints[1];
    law->node_dim = ints[2];
    law->node_left = ints[3];
    law->node_right = ints[4];
    law->leaf_items = ints[5];
    law->A_rows = dbls[0];
    law->b = dbls[1];
    law->gain = dbls[2];
    law->offset = dbls[3];
    law->lower = dbls[4];
    law->upper = dbls[5];
    law->node_split = dbls[6];
    law->base_lo = dbls[7];
    law->base_hi = dbls[8];
    law->travel_lo = dbls[9];
    law->travel_hi = dbls[10];
    law->base_lower = dbls[11][0];
    law->base_upper = dbls[11][1];
    law->base_index = 2;
    law->n_rows = (int)lens[1];
    law->n_nodes = (int)lens[6];
    law->input_bound = dbls[12][0];
    law->node_normal = dbls[13];
    return pos;
}

#endif
