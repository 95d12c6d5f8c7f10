/* inner.c - the inner-loop law (16)-(18) with the projection integral action (24)-(26). */
#include <math.h>

#include "flexbeam.h"

/* The law's bodies take their sizes as arguments: the entry points run them with the sizes
 * of their parameters, and with the sizes fixed for the one-mode law on the 3-mode filter
 * (n_ref = 4, n = 9, every shipped config's), where the constants unroll the loops: the same
 * operations in the same order, so the same bits. */
#ifndef FLEXBEAM_GENERIC_KERNELS_ONLY  /* 1: the generic bodies only, the Youla step dense
                                          (test_fixed_kernels.c) */
#define FLEXBEAM_GENERIC_KERNELS_ONLY 0
#endif
#if defined(__GNUC__) || defined(__clang__)
#define INNER_INLINE static inline __attribute__((always_inline))
#else
#define INNER_INLINE static inline
#endif

static int all_finite(int n, const flexbeam_real *v)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) {
            return 0;
        }
    }
    return 1;
}

/* sigma_1 of (18) with D' = D + epsilon; zero when z^T P B = 0 or z^T Q z >= 2 |z^T P B| D'. */
static flexbeam_real sigma_1(flexbeam_real zQz, flexbeam_real zPB, flexbeam_real d_total)
{
    flexbeam_real a = FLEXBEAM_FABS(zPB);
    if (a == 0.0 || zQz >= 2.0 * a * d_total) {
        return 0.0;
    }
    return (zPB > 0.0 ? d_total : -d_total) - zQz / (2.0 * zPB);
}

/* sigma(Kz) of (17) for z = x - x_r, with V, z'PB and Kz; sets FLEXBEAM_OUTSIDE_OMEGA
 * (n = p->n). */
static int law_sigma(const flexbeam_inner_params *p, int n, const flexbeam_real *z,
                     flexbeam_inner_output *out)
{
    flexbeam_real V = 0.0, zQz = 0.0, zPB = 0.0, Kz = 0.0, sig;
    int i, j, status = FLEXBEAM_OK;

    for (i = 0; i < n; ++i) {
        const flexbeam_real *Pi = p->P + i * n, *Qi = p->Q + i * n;
        flexbeam_real pz = 0.0, qz = 0.0;
        for (j = 0; j < n; ++j) {
            pz += Pi[j] * z[j];
            qz += Qi[j] * z[j];
        }
        V += z[i] * pz;
        zQz += z[i] * qz;
        zPB += z[i] * p->PB[i];
        Kz += p->K[i] * z[i];
    }
    if (V <= p->c1) {
        sig = Kz;
    } else {
        flexbeam_real d_total = p->sigma_disturbance + p->epsilon, s1;
        if (p->switching == FLEXBEAM_SWITCHING_ONE_STEP) {
            s1 = 0.0;
            for (i = 0; i < n; ++i) {
                s1 += p->step_row[i] * z[i];
            }
            s1 = s1 > d_total ? d_total : (s1 < -d_total ? -d_total : s1);
        } else {
            s1 = sigma_1(zQz, zPB, d_total);
        }
        if (V <= p->c2) {
            sig = ((V - p->c1) * s1 + (p->c2 - V) * Kz) / (p->c2 - p->c1);
        } else {
            status |= FLEXBEAM_OUTSIDE_OMEGA;
            if (p->c_relax <= p->c2) {
                sig = s1;
            } else if (V < p->c_relax) {
                sig = ((p->c_relax - V) * s1 + (V - p->c2) * Kz) / (p->c_relax - p->c2);
            } else {
                sig = Kz;
            }
        }
    }
    out->V = V;
    out->sigma = sig;
    out->zPB = zPB;
    out->Kz = Kz;
    return status;
}

static void clear_output(flexbeam_inner_output *out)
{
    out->u = 0.0;
    out->V = 0.0;
    out->sigma = 0.0;
    out->zPB = 0.0;
    out->Kz = 0.0;
}

int flexbeam_inner_step(const flexbeam_inner_params *p, flexbeam_inner_state *s,
                        const flexbeam_real *x, const flexbeam_real *x_r, flexbeam_real u_r,
                        flexbeam_inner_output *out)
{
    flexbeam_real z[FLEXBEAM_MAX_STATES];
    flexbeam_real u;
    int n = p->n, i, status;

    clear_output(out);
    if (n < 1 || n > FLEXBEAM_MAX_STATES) {
        return FLEXBEAM_BAD_SIZE;
    }
    if (!all_finite(n, x) || !all_finite(n, x_r) || !isfinite(u_r)) {
        return FLEXBEAM_NONFINITE_INPUT;
    }
    for (i = 0; i < n; ++i) {
        z[i] = x[i] - x_r[i];
    }
    status = law_sigma(p, n, z, out);
    u = u_r - out->sigma;
    if (p->integrator) {
        flexbeam_real dh;
        u -= s->delta_hat;
        dh = s->delta_hat + p->dt * 2.0 * p->integrator_gain * out->zPB;
        if (dh > p->integrator_bound) {
            dh = p->integrator_bound;
        } else if (dh < -p->integrator_bound) {
            dh = -p->integrator_bound;
        }
        s->delta_hat = dh;
    }
    if (FLEXBEAM_FABS(u) > p->input_limit) {
        status |= FLEXBEAM_SATURATED;
    }
    out->u = u;
    return status;
}

/* The block bounds in range and rising from 0 to nq (QA's zeros: flexbeam_youla_blocks_check). */
static int blocks_ok(const flexbeam_estimator_params *ep)
{
    int b, nb = ep->nq_blocks;
    if (nb == 0) {
        return 1;
    }
    if (nb < 0 || nb > ep->nq || !ep->QA_blocks || ep->QA_blocks[0] != 0
        || ep->QA_blocks[nb] != ep->nq) {
        return 0;
    }
    for (b = 0; b < nb; ++b) {
        if (ep->QA_blocks[b + 1] <= ep->QA_blocks[b]) {
            return 0;
        }
    }
    return 1;
}

int flexbeam_youla_blocks_check(const flexbeam_estimator_params *ep)
{
    int b, i, j, nq = ep->nq;
    if (nq < 0 || nq > FLEXBEAM_MAX_YOULA_STATES || !blocks_ok(ep)
        || (nq > 0 && ep->nq_blocks > 0 && !ep->QA)) {
        return FLEXBEAM_BAD_SIZE;
    }
    if (ep->QA_bands) {                 /* the sizes first: a block of 3 is BAD_SIZE */
        if (ep->nq_blocks == 0 || !ep->QB) {
            return FLEXBEAM_BAD_SIZE;
        }
        for (b = 0; b < ep->nq_blocks; ++b) {
            if (ep->QA_blocks[b + 1] - ep->QA_blocks[b] > 2) {
                return FLEXBEAM_BAD_SIZE;
            }
        }
    }
    for (b = 0; b < ep->nq_blocks; ++b) {
        const int lo = ep->QA_blocks[b], hi = ep->QA_blocks[b + 1];
        for (i = lo; i < hi; ++i) {
            for (j = 0; j < nq; ++j) {
                if ((j < lo || j >= hi) && ep->QA[(long)i * nq + j] != 0.0) {
                    return FLEXBEAM_BAD_PARAMS;
                }
            }
            if (ep->QA_bands) {
                /* each band entry == the entry it stands for: a zero of either sign
                   matches a zero (its sign reaches no sum), NaN matches nothing */
                const flexbeam_real *band = ep->QA_bands;
                const flexbeam_real *Ai = ep->QA + (long)i * nq;
                if (band[i] != (i > lo ? Ai[i - 1] : 0.0) || band[nq + i] != Ai[i]
                    || band[2 * nq + i] != (i + 1 < hi ? Ai[i + 1] : 0.0)) {
                    return FLEXBEAM_BAD_PARAMS;
                }
                for (j = 0; j < FLEXBEAM_YOULA_INPUTS; ++j) {
                    if (band[(3 + j) * nq + i] != ep->QB[FLEXBEAM_YOULA_INPUTS * i + j]) {
                        return FLEXBEAM_BAD_PARAMS;
                    }
                }
            }
        }
    }
    return FLEXBEAM_OK;
}

/* The Youla filter's output r = QC xq in its eight lanes (flexbeam_estimated_inner_step in
 * flexbeam.h): lane l sums QC[i] xq[i] for i = l, l + 8, l + 16, ... rising from +0.0, then
 * r = ((s0 + s4) + (s1 + s5)) + ((s2 + s6) + (s3 + s7)). The lanes are independent sums, so
 * they run in vector lanes, and the chain of additions is nq / 8 long instead of nq. Every
 * path of the step (dense, blocks, bands) calls this one. */
#ifndef FLEXBEAM_YOULA_SEQUENTIAL  /* 1: r's QC xq with i rising, as earlier versions summed it
                                     (a test build: tests/test_fixed_kernels.py) */
#define FLEXBEAM_YOULA_SEQUENTIAL 0
#endif
INNER_INLINE flexbeam_real youla_output(int nq, const flexbeam_real *restrict QC,
                                        const flexbeam_real *restrict xq)
{
    flexbeam_real s[8] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    int i, l;
    if (FLEXBEAM_YOULA_SEQUENTIAL) {
        for (i = 0; i < nq; ++i) {
            s[0] += QC[i] * xq[i];
        }
        return s[0];
    }
    for (i = 0; i + 8 <= nq; i += 8) {
        for (l = 0; l < 8; ++l) {
            s[l] += QC[i + l] * xq[i + l];
        }
    }
    for (l = 0; l < 8; ++l) {          /* the last nq % 8 terms, each in its own lane */
        if (i + l < nq) {
            s[l] += QC[i + l] * xq[i + l];
        }
    }
    return ((s[0] + s[4]) + (s[1] + s[5])) + ((s[2] + s[6]) + (s[3] + s[7]));
}

/* The Youla filter's state step xq+ = QA xq + QB iota into xq_next, QA dense. */
static void youla_dense(const flexbeam_estimator_params *ep, const flexbeam_real *xq,
                        const flexbeam_real *innov, flexbeam_real u_r, flexbeam_real *xq_next)
{
    const int nq = ep->nq;
    int i, j;
    for (i = 0; i < nq; ++i) {
        const flexbeam_real *Ai = ep->QA + i * nq;
        const flexbeam_real *Bi = ep->QB + FLEXBEAM_YOULA_INPUTS * i;
        flexbeam_real a = 0.0;
        for (j = 0; j < nq; ++j) {
            a += Ai[j] * xq[j];
        }
        xq_next[i] = a + Bi[0] * innov[0] + Bi[1] * innov[1] + Bi[2] * u_r;
    }
}

/* The same step by QA's diagonal blocks: each row sums the columns of its block, in the
 * dense order from +0.0, skipping only products with QA's exact zeros (the same sums while
 * xq is finite; see flexbeam_estimated_inner_step in flexbeam.h). Blocks of 1 and 2 states
 * (the basis's low-passes and resonances) are written out. Returns r = QC xq
 * (youla_output). */
static flexbeam_real youla_blocks(const flexbeam_estimator_params *ep, const flexbeam_real *xq,
                                  const flexbeam_real *innov, flexbeam_real u_r,
                                  flexbeam_real *xq_next)
{
    const int nq = ep->nq, nb = ep->nq_blocks;
    const flexbeam_real *QA = ep->QA, *QB = ep->QB;
    int b, i, j;
    for (b = 0; b < nb; ++b) {
        const int lo = ep->QA_blocks[b], hi = ep->QA_blocks[b + 1];
        if (hi - lo == 1) {
            const flexbeam_real *Bi = QB + FLEXBEAM_YOULA_INPUTS * lo;
            const flexbeam_real x0 = xq[lo];
            flexbeam_real a = 0.0;
            a += QA[(long)lo * nq + lo] * x0;
            xq_next[lo] = a + Bi[0] * innov[0] + Bi[1] * innov[1] + Bi[2] * u_r;
        } else if (hi - lo == 2) {
            const flexbeam_real *A0 = QA + (long)lo * nq + lo, *A1 = A0 + nq;
            const flexbeam_real *B0 = QB + FLEXBEAM_YOULA_INPUTS * lo;
            const flexbeam_real *B1 = B0 + FLEXBEAM_YOULA_INPUTS;
            const flexbeam_real x0 = xq[lo], x1 = xq[lo + 1];
            flexbeam_real a0 = 0.0, a1 = 0.0;
            a0 += A0[0] * x0;
            a0 += A0[1] * x1;
            a1 += A1[0] * x0;
            a1 += A1[1] * x1;
            xq_next[lo] = a0 + B0[0] * innov[0] + B0[1] * innov[1] + B0[2] * u_r;
            xq_next[lo + 1] = a1 + B1[0] * innov[0] + B1[1] * innov[1] + B1[2] * u_r;
        } else {
            for (i = lo; i < hi; ++i) {
                const flexbeam_real *Ai = QA + (long)i * nq;
                const flexbeam_real *Bi = QB + FLEXBEAM_YOULA_INPUTS * i;
                flexbeam_real a = 0.0;
                for (j = lo; j < hi; ++j) {
                    a += Ai[j] * xq[j];
                }
                xq_next[i] = a + Bi[0] * innov[0] + Bi[1] * innov[1] + Bi[2] * u_r;
            }
        }
    }
    return youla_output(nq, ep->QC, xq);
}

/* With FLEXBEAM_CLONES (the Python package's library, a hosted build), kernels whose loops
 * run in vector lanes are built twice and one is picked at load (GCC's target_clones on
 * x86-64 GNU/Linux): for AVX2 and for the baseline. AVX2 here is wider lanes only: it does
 * not bring FMA (a separate target), so every operation is the same IEEE double multiply
 * or add and the results are the same bits. Off by default: the pick needs libgcc's CPU
 * model, a writable global, which a controller on a target must not link. */
#if defined(FLEXBEAM_CLONES) && defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 6 \
    && defined(__x86_64__) && defined(__gnu_linux__)
#define FLEXBEAM_VECTOR_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define FLEXBEAM_VECTOR_CLONES
#endif

/* The same step on QA_bands (every block of 1 or 2 states): row i is
 * ((+0.0 + sub_i xq[i-1]) + diag_i xq[i]) + super_i xq[i+1], then its three input terms, in
 * the dense order; the band's zeros stand for the entries outside the row's block, whose
 * products leave the sums' bits (flexbeam_estimated_inner_step). The first and the last
 * rows drop the term that would read outside xq (its band entry is 0). The rows are
 * contiguous, so the loop runs in vector lanes. Returns r = QC xq (youla_output). */
FLEXBEAM_VECTOR_CLONES
static flexbeam_real youla_bands(const flexbeam_estimator_params *ep,
                                 const flexbeam_real *restrict xq,
                                 const flexbeam_real *restrict innov, flexbeam_real u_r,
                                 flexbeam_real *restrict xq_next)
{
    const int nq = ep->nq;
    const flexbeam_real *restrict sub = ep->QA_bands, *restrict diag = sub + nq;
    const flexbeam_real *restrict sup = diag + nq, *restrict b0 = sup + nq;
    const flexbeam_real *restrict b1 = b0 + nq, *restrict b2 = b1 + nq;
    const flexbeam_real n0 = innov[0], n1 = innov[1];
    const flexbeam_real r = youla_output(nq, ep->QC, xq);
    flexbeam_real a;
    int i, last = nq - 1;
    a = 0.0;
    a += diag[0] * xq[0];
    if (nq > 1) {
        a += sup[0] * xq[1];
    }
    xq_next[0] = ((a + b0[0] * n0) + b1[0] * n1) + b2[0] * u_r;
    for (i = 1; i < last; ++i) {
        flexbeam_real s = 0.0;
        s += sub[i] * xq[i - 1];
        s += diag[i] * xq[i];
        s += sup[i] * xq[i + 1];
        xq_next[i] = ((s + b0[i] * n0) + b1[i] * n1) + b2[i] * u_r;
    }
    if (last > 0) {
        a = 0.0;
        a += sub[last] * xq[last - 1];
        a += diag[last] * xq[last];
        xq_next[last] = ((a + b0[last] * n0) + b1[last] * n1) + b2[last] * u_r;
    }
    return r;
}

static int estimator_ok(const flexbeam_inner_params *ip, const flexbeam_estimator_params *ep)
{
    int i;
    if (ip->n < 1 || ip->n > FLEXBEAM_MAX_STATES || ep->n < 1 || ep->n > FLEXBEAM_MAX_STATES
        || ep->n_ref != ip->n || ep->disturbance_index < 0 || ep->disturbance_index >= ep->n
        || (ep->delay != 0 && ep->delay != 1) || ep->nq < 0 || ep->nq > FLEXBEAM_MAX_YOULA_STATES
        || (!ep->QD && ep->nq != 0) || (ep->nq > 0 && (!ep->QA || !ep->QB || !ep->QC))
        || (!ep->QA_bands && !blocks_ok(ep))) {
        return 0;
    }
    for (i = 0; i < ep->n_ref; ++i) {
        if (ep->ref_index[i] < 0 || ep->ref_index[i] >= ep->n) {
            return 0;
        }
    }
    return 1;
}

/* nr = ip->n, n = ep->n. */
INNER_INLINE int estimated_step(const flexbeam_inner_params *ip,
                                const flexbeam_estimator_params *ep,
                                flexbeam_estimator_state *es, flexbeam_inner_state *s,
                                const flexbeam_real *y, const flexbeam_real *x_r, flexbeam_real u_r,
                                flexbeam_inner_output *out, int nr, int n)
{
    flexbeam_real xh[FLEXBEAM_MAX_STATES], z[FLEXBEAM_MAX_STATES];
    flexbeam_real innov[FLEXBEAM_ESTIMATOR_OUTPUTS], u, dh, s_u, dbar = ip->integrator_bound;
    int i, j, status;

    clear_output(out);
    if (!estimator_ok(ip, ep)) {
        return FLEXBEAM_BAD_SIZE;
    }
    if (!all_finite(FLEXBEAM_ESTIMATOR_OUTPUTS, y) || !all_finite(ip->n, x_r) || !isfinite(u_r)) {
        return FLEXBEAM_NONFINITE_INPUT;
    }
    for (j = 0; j < FLEXBEAM_ESTIMATOR_OUTPUTS; ++j) {
        const flexbeam_real *Cj = ep->C + j * n;
        flexbeam_real c = 0.0;
        for (i = 0; i < n; ++i) {
            c += Cj[i] * es->x[i];
        }
        innov[j] = y[j] - c;
    }
    for (i = 0; i < n; ++i) {
        xh[i] = es->x[i] + ep->L[2 * i] * innov[0] + ep->L[2 * i + 1] * innov[1];
    }
    for (i = 0; i < nr; ++i) {
        z[i] = xh[ep->ref_index[i]] - x_r[i];
    }
    status = law_sigma(ip, nr, z, out);
    dh = xh[ep->disturbance_index];
    if (dh > dbar) {
        dh = dbar;
    } else if (dh < -dbar) {
        dh = -dbar;
    }
    s->delta_hat = dh;
    u = u_r - out->sigma - dh;
    {
        flexbeam_real damp = 0.0;
        for (i = 0; i < n; ++i) {
            damp += ep->K_modes[i] * xh[i];
        }
        if (damp > ep->modes_limit) {
            damp = ep->modes_limit;
        } else if (damp < -ep->modes_limit) {
            damp = -ep->modes_limit;
        }
        u -= damp;
    }
    if (ep->QD) {
        /* the Youla term r = QC xq + QD iota, then xq+ = QA xq + QB iota, with the filter's
           input iota = (nu, u_r): the innovation and the reference input */
        flexbeam_real xq[FLEXBEAM_MAX_YOULA_STATES], r = 0.0;
        const int nq = ep->nq;
        if (ep->nq_blocks > 0 && !FLEXBEAM_GENERIC_KERNELS_ONLY) {
            r = ep->QA_bands ? youla_bands(ep, es->xq, innov, u_r, xq)
                             : youla_blocks(ep, es->xq, innov, u_r, xq);
            r += ep->QD[0] * innov[0] + ep->QD[1] * innov[1] + ep->QD[2] * u_r;
            /* a finite r means every xq[i] and innovation is finite (QC[i] xq[i] or
               QD[j] nu_j is NaN or infinite otherwise), so the block step has the dense
               step's values; else the dense step spreads NaN as before */
            if (!isfinite(r)) {
                youla_dense(ep, es->xq, innov, u_r, xq);
            }
        } else {
            r = youla_output(nq, ep->QC, es->xq);
            r += ep->QD[0] * innov[0] + ep->QD[1] * innov[1] + ep->QD[2] * u_r;
            youla_dense(ep, es->xq, innov, u_r, xq);
        }
        u += r;
        for (i = 0; i < nq; ++i) {
            es->xq[i] = xq[i];
        }
    }
    if (FLEXBEAM_FABS(u) > ip->input_limit) {
        status |= FLEXBEAM_SATURATED;
    }
    out->u = u;
    s_u = flexbeam_saturate(u, ep->input_limit);
    {
        /* the input over this sample: this one's, or (delay) the last one's */
        flexbeam_real applied = ep->delay ? es->u_held : s_u;
        for (i = 0; i < n; ++i) {
            const flexbeam_real *Ai = ep->A + i * n;
            flexbeam_real a = 0.0;
            for (j = 0; j < n; ++j) {
                a += Ai[j] * xh[j];
            }
            es->x[i] = a + ep->B[i] * applied;
        }
        es->u_held = s_u;
    }
    return status;
}

int flexbeam_estimated_inner_step(const flexbeam_inner_params *ip,
                                  const flexbeam_estimator_params *ep,
                                  flexbeam_estimator_state *es, flexbeam_inner_state *s,
                                  const flexbeam_real *y, const flexbeam_real *x_r, flexbeam_real u_r,
                                  flexbeam_inner_output *out)
{
    if (ip->n == 4 && ep->n == 9 && !FLEXBEAM_GENERIC_KERNELS_ONLY) {
        return estimated_step(ip, ep, es, s, y, x_r, u_r, out, 4, 9);
    }
    return estimated_step(ip, ep, es, s, y, x_r, u_r, out, ip->n, ep->n);
}
