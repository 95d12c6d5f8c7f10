/* vectors.h - read Python-generated reference vectors (raw little-endian float64) in C tests. */
#ifndef FLEXBEAM_TEST_VECTORS_H
#define FLEXBEAM_TEST_VECTORS_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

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

#endif
