/* The compiled closed loop of design/simulate.py (issue 20), in C: see design/kernels/__init__.py.
 *
 * Built by design/kernels/build.py, which prepends the constants this file uses (register and
 * opcode numbers from design/kernels/blocks.py, the exp/tanh coefficients from
 * design/kernels/mathfn.py, as hexadecimal floats) and compiles it with
 * -O3 -march=native -ffp-contract=off: no fused multiply-add the source does not write
 * (fma() where it does), no reassociation, so the arithmetic is the source's, in its order.
 *
 * The loop is design.simulate._simulate's, sample by sample and in the same order (the divergence
 * check and parking, the sensor, the policy, torque noise and the torque check, recording, the
 * zero-order hold, ETDRK4 with its sub-steps, the linear rows Y = P x), for one *tile* of at most
 * TILE consecutive runs at a time, every sample of the chunk before the next tile. Every loop
 * over the runs of a tile has a straight-line body so that the compiler vectorises it.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

typedef int64_t i64;
#define RD(name) reg[REG_##name]

/* ------------------------------------------------------------------ exp and tanh (mathfn.py) */
static inline double bits_as_double(i64 b) { double d; memcpy(&d, &b, sizeof d); return d; }

static inline double vexp(double x)
{
    double xc = x > -746.0 ? x : -746.0;  /* maxpd, minpd: NaN -> -746 here (replaced at the end) */
    xc = xc < 710.0 ? xc : 710.0;
    double nf = floor(EXP_LOG2E * xc + 0.5);
    double r = fma(-nf, EXP_LN2_HI, xc);
    r = fma(-nf, EXP_LN2_LO, r);
    double p = fma(EXP_C13, r, EXP_C12);
    p = fma(p, r, EXP_C11);
    p = fma(p, r, EXP_C10);
    p = fma(p, r, EXP_C9);
    p = fma(p, r, EXP_C8);
    p = fma(p, r, EXP_C7);
    p = fma(p, r, EXP_C6);
    p = fma(p, r, EXP_C5);
    p = fma(p, r, EXP_C4);
    p = fma(p, r, EXP_C3);
    p = fma(p, r, EXP_C2);
    p = fma(p, r, 1.0);
    double e = fma(p, r, 1.0);
    i64 n = (i64)nf;
    i64 n1 = n >> 1;  /* 2^n as 2^n1 2^(n - n1): each a normal power of two for n in [-1076, 1024] */
    e = e * bits_as_double((n1 + 1023) << 52) * bits_as_double((n - n1 + 1023) << 52);
    e = x > EXP_OVERFLOW ? INFINITY : e;
    return x != x ? x : e;
}

static inline double vtanh(double x)
{
    double a = fabs(x);
    double z = x * x;
    double small = x + x * z * (((TANH_P0 * z + TANH_P1) * z + TANH_P2) / (((z + TANH_Q0) * z + TANH_Q1) * z + TANH_Q2));
    double e = vexp(2.0 * (a > 20.0 ? 20.0 : a));  /* tanh(20) = 1 - 8e-18: 1.0 in float64 */
    double big = 1.0 - 2.0 / (e + 1.0);
    big = x < 0.0 ? -big : big;
    return a < 0.625 ? small : big;  /* NaN: a < 0.625 is false, big is NaN */
}

static inline double sat(double x)
{
    x = x < -1.0 ? -1.0 : x;  /* NaN stays NaN, as numpy's minimum(maximum(x, -1), 1) */
    return x > 1.0 ? 1.0 : x;
}

/* exp and tanh of an array: what the tests compare with numpy */
void kernel_exp_tanh(const double *x, double *e, double *t, i64 n)
{
    for (i64 j = 0; j < n; j++) {
        e[j] = vexp(x[j]);
        t[j] = vtanh(x[j]);
    }
}

typedef double (*Rows)[TILE];  /* rows of a tile: Rows a; a[i][j], run j */
typedef double (*restrict RowsR)[TILE];  /* the same, not aliased by another argument */

/* ------------------------------------------------------------------ the controller's blocks */
static void op_surface(RowsR reg, int n, const double *par)
{
    double lam = par[0];
    for (int j = 0; j < TILE; j++) {
        double e = RD(r)[j] - RD(theta_m)[j];
        double ed = RD(r_dot)[j] - RD(theta_dot_m)[j];
        RD(e)[j] = e;
        RD(e_dot)[j] = ed;
        RD(S)[j] = lam * e + ed;
    }
}

/* m[l] = exp(z_l - max_l z_l) (or exp(z_l)), z_l = (clip(u) - c_l)^2 nhp_l; rows nr, nr + 1: scratch */
static void memberships(RowsR reg, int n, const double *par, int nr, int src, RowsR m, int shift)
{
    double lo = par[0], hi = par[1];
    const double *u0 = reg[src];
    double *mx = m[nr], *u = m[nr + 1];
    for (int j = 0; j < TILE; j++) {
        double v = u0[j];
        v = v < lo ? lo : v;
        u[j] = v > hi ? hi : v;
    }
    for (int j = 0; j < TILE; j++) {
        double d = u[j] - par[2];
        m[0][j] = mx[j] = d * d * par[2 + nr];
    }
    for (int l = 1; l < nr; l++) {
        double c = par[2 + l], q = par[2 + nr + l];
        double *ml = m[l];
        for (int j = 0; j < TILE; j++) {
            double d = u[j] - c;
            double z = d * d * q;
            ml[j] = z;
            mx[j] = mx[j] >= z ? mx[j] : z;  /* NaN wins, as numpy's maximum */
        }
    }
    if (!shift)  /* exp(z - 0) is exp(z), bit for bit: one loop for both */
        for (int j = 0; j < TILE; j++)
            mx[j] = 0.0;
    for (int l = 0; l < nr; l++) {
        double *ml = m[l];
        for (int j = 0; j < TILE; j++)
            ml[j] = vexp(ml[j] - mx[j]);
    }
}

static void op_estimate(RowsR reg, int n, const double *par, int nr, int src, int dst, RowsR m, RowsR acc)
{
    memberships(reg, n, par, nr, src, m, 1);
    const double *y = par + 2 + 2 * nr;
    double *num = acc[0], *den = acc[1];
    for (int j = 0; j < TILE; j++) {
        num[j] = m[0][j] * y[0];
        den[j] = m[0][j];
    }
    for (int l = 1; l < nr; l++) {
        double yl = y[l];
        for (int j = 0; j < TILE; j++) {
            num[j] = fma(m[l][j], yl, num[j]);  /* BLAS's order: one fused multiply-add per term */
            den[j] = den[j] + m[l][j];
        }
    }
    for (int j = 0; j < TILE; j++)
        reg[dst][j] = num[j] / den[j];
}

/* k_s, k_i from omega_sf, omega_if and d_hat (eq. 21; design.fuzzy._eq21) */
static void eq21(RowsR reg, int n, const double *om_s, const double *om_i, int normalise)
{
    for (int j = 0; j < TILE; j++) {
        double dh = RD(d_hat)[j];
        RD(k_s)[j] = vtanh(0.5 * om_s[j] * dh);
        RD(k_i)[j] = vtanh(0.5 * om_i[j] * dh);
    }
    if (normalise)
        for (int j = 0; j < TILE; j++) {
            double fs = RD(k_s)[j], fi = RD(k_i)[j], os = om_s[j], oi = om_i[j];
            double tot = fs + fi;
            int ok = tot != 0.0;
            double ks = (ok ? fs : os) / (ok ? tot : os + oi);
            RD(k_s)[j] = ks;
            RD(k_i)[j] = 1.0 - ks;
        }
}

static void op_fused(RowsR reg, int n, const double *par, int nr, int src, int flags, RowsR m, RowsR acc)
{
    memberships(reg, n, par, nr, src, m, (flags & 1) != 0);
    const double *P = par + 2 + 2 * nr;  /* (nr, 4) row-major: y, omega_s, omega_i, 1 */
    double *v0 = acc[0], *v1 = acc[1], *v2 = acc[2], *v3 = acc[3];
    for (int j = 0; j < TILE; j++) {
        double w = m[0][j];
        v0[j] = w * P[0];
        v1[j] = w * P[1];
        v2[j] = w * P[2];
        v3[j] = w * P[3];
    }
    for (int l = 1; l < nr; l++) {
        double p0 = P[4 * l], p1 = P[4 * l + 1], p2 = P[4 * l + 2], p3 = P[4 * l + 3];
        const double *ml = m[l];
        for (int j = 0; j < TILE; j++) {
            double w = ml[j];
            v0[j] = fma(w, p0, v0[j]);  /* the matrix product's order (design.fuzzy.FusedFuzzy) */
            v1[j] = fma(w, p1, v1[j]);
            v2[j] = fma(w, p2, v2[j]);
            v3[j] = fma(w, p3, v3[j]);
        }
    }
    for (int j = 0; j < TILE; j++) {
        RD(d_hat)[j] = v0[j] / v3[j];
        v1[j] = v1[j] / v3[j];
        v2[j] = v2[j] / v3[j];
    }
    eq21(reg, n, v1, v2, (flags & 2) != 0);
}

static void op_weights(RowsR reg, int n, const double *par, int nr, int src, int flags, RowsR m, RowsR acc)
{
    memberships(reg, n, par, nr, src, m, 1);
    const double *ps = par + 2 + 2 * nr, *pi = ps + nr;
    double *s = acc[0], *i = acc[1], *den = acc[2];
    for (int j = 0; j < TILE; j++) {
        double w = m[0][j];
        s[j] = w * ps[0];
        i[j] = w * pi[0];
        den[j] = w;
    }
    for (int l = 1; l < nr; l++) {
        double a = ps[l], b = pi[l];
        const double *ml = m[l];
        for (int j = 0; j < TILE; j++) {
            double w = ml[j];
            s[j] = fma(w, a, s[j]);
            i[j] = fma(w, b, i[j]);
            den[j] = den[j] + w;
        }
    }
    for (int j = 0; j < TILE; j++) {
        s[j] = s[j] / den[j];
        i[j] = i[j] / den[j];
    }
    eq21(reg, n, s, i, (flags & 2) != 0);
}

static void op_smc_printed(RowsR reg, int n, const double *par)
{
    double k = par[0], inv_phi = par[1];
    for (int j = 0; j < TILE; j++) {
        double s = RD(S)[j];
        RD(tau_s)[j] = s - sat(s * inv_phi) * k;
    }
}

static void op_smc_equivalent(RowsR reg, int n, const double *par)
{
    double Jl = par[0], J = par[1], k = par[2], inv_phi = par[3];
    for (int j = 0; j < TILE; j++) {
        double out = Jl * RD(e_dot)[j] + J * RD(r_ddot)[j];
        out = out - RD(d_hat)[j];
        RD(tau_s)[j] = out + sat(RD(S)[j] * inv_phi) * k;
    }
}

static void op_hinf_static(RowsR reg, int n, const double *par, int which)
{
    double K = par[0];
    int src = which == 0 ? REG_e : (which == 1 ? REG_theta_m : (which == 2 ? REG_S : REG_e_dot));
    double Ks = which == 1 ? -K : K;
    for (int j = 0; j < TILE; j++)
        RD(tau_inf)[j] = Ks * reg[src][j];
}

static void op_hinf_synthesised(RowsR reg, int n, const double *par, RowsR Z, int st, int ff)
{
    double ke = par[0], ked = par[1], ad = par[2], bd = par[3], scale = par[4], J = par[5];
    for (int j = 0; j < TILE; j++) {
        double v = Z[st][j];
        double u = (ke * RD(e)[j] + ked * RD(e_dot)[j]) * bd;
        Z[st][j] = ad * v + u;
        RD(tau_inf)[j] = scale * v;
    }
    if (ff)
        for (int j = 0; j < TILE; j++)
            RD(tau_inf)[j] = RD(tau_inf)[j] + (J * RD(r_ddot)[j] - RD(d_hat)[j]);
}

static void op_hybrid(RowsR reg, int n)
{
    for (int j = 0; j < TILE; j++)
        RD(tau)[j] = RD(k_s)[j] * RD(tau_s)[j] + RD(k_i)[j] * RD(tau_inf)[j];
}

static void op_copy(RowsR reg, int n, int src, int dst)
{
    for (int j = 0; j < TILE; j++)
        reg[dst][j] = reg[src][j];
}

static void op_add(RowsR reg, int n, int a, int b, int dst)
{
    for (int j = 0; j < TILE; j++)
        reg[dst][j] = reg[a][j] + reg[b][j];
}

static void op_observer_begin(RowsR reg, int n, RowsR Z, int st)
{
    for (int j = 0; j < TILE; j++) {
        RD(theta_raw)[j] = RD(theta_m)[j];
        RD(theta_m)[j] = Z[st][j];
        RD(theta_dot_m)[j] = Z[st + 1][j];
    }
}

static void op_observer_end(RowsR reg, int n, const double *par, RowsR Z, int st, int dh)
{
    double p00 = par[0], p01 = par[1], g00 = par[2], g01 = par[3];
    double p10 = par[4], p11 = par[5], g10 = par[6], g11 = par[7], J = par[8];
    const double *d = reg[dh >= 0 ? dh : REG_theta_raw];
    for (int j = 0; j < TILE; j++) {
        double dj = dh >= 0 ? d[j] : 0.0;
        double u = (RD(tau)[j] + dj) / J;
        double a = Z[st][j], b = Z[st + 1][j], y = RD(theta_raw)[j];
        Z[st][j] = p00 * a + p01 * b + g00 * y + g01 * u;
        Z[st + 1][j] = p10 * a + p11 * b + g10 * y + g11 * u;
    }
}

static void op_lti(RowsR reg, int n, const double *par, RowsR Z, int st, int nz, int dst, RowsR acc)
{
    double D0 = par[0], D1 = par[1];
    const double *C = par + 2, *A = par + 2 + nz, *B = par + 2 + nz + nz * nz;
    double *y0 = acc[0], *y1 = acc[1], *out = reg[dst];
    for (int j = 0; j < TILE; j++) {
        y0[j] = RD(theta_m)[j] - RD(r)[j];
        y1[j] = RD(theta_dot_m)[j] - RD(r_dot)[j];
        out[j] = y0[j] * D0 + y1[j] * D1;
    }
    for (int l = 0; l < nz; l++) {
        double c = C[l];
        for (int j = 0; j < TILE; j++)
            out[j] = out[j] + Z[st + l][j] * c;
    }
    for (int i = 0; i < nz; i++) {  /* z+ into acc rows 2.., then copied (every row reads the old z) */
        double *zi = acc[2 + i];
        double a0 = A[i * nz];
        for (int j = 0; j < TILE; j++)
            zi[j] = Z[st][j] * a0;
        for (int l = 1; l < nz; l++) {
            double a = A[i * nz + l];
            for (int j = 0; j < TILE; j++)
                zi[j] = zi[j] + Z[st + l][j] * a;
        }
        double b0 = B[2 * i], b1 = B[2 * i + 1];
        for (int j = 0; j < TILE; j++)
            zi[j] = zi[j] + (y0[j] * b0 + y1[j] * b1);
    }
    for (int i = 0; i < nz; i++)
        for (int j = 0; j < TILE; j++)
            Z[st + i][j] = acc[2 + i][j];
}

static void op_feedforward(RowsR reg, int n, const double *par, int src, int dst)
{
    double J = par[0], a = par[1], b = par[2], c = par[3], alpha = par[4];
    const double *al = reg[src >= 0 ? src : REG_r_dot];
    for (int j = 0; j < TILE; j++) {
        double aj = src >= 0 ? al[j] : alpha;
        double rd = RD(r_dot)[j];
        double d = (0.0 + a) + b * vexp(-aj * rd) + c * rd;
        reg[dst][j] = J * RD(r_ddot)[j] - d;
    }
}

/* tau_ff = J r_ddot - d_mid(r_dot), d_mid = a + c r_dot + b (exp(-alpha_min r_dot) +
   exp(-alpha_max r_dot)) / 2 (design.sampled_loop.feedforward_torque, "midrange") */
static void op_feedforward_midrange(RowsR reg, int n, const double *par, int dst)
{
    double J = par[0], a = par[1], b_half = par[2], c = par[3], nlo = par[4], nhi = par[5];
    for (int j = 0; j < TILE; j++) {
        double rd = RD(r_dot)[j];
        double d = a + c * rd + b_half * (vexp(nlo * rd) + vexp(nhi * rd));
        reg[dst][j] = J * RD(r_ddot)[j] - d;
    }
}

/* (delta, delta', delta'') of (1 - sigma(t inv)) (p + q t), 0 for t inv >= 1
   (design.startup._blend, in its order) */
static inline void blend(double t, double inv, double p, double q, double *d0, double *d1, double *d2)
{
    double s = t * inv;
    int on = s < 1.0;
    s = on ? s : 1.0;
    double s2 = s * s;
    double sig = s2 * s * (10.0 + s * (-15.0 + 6.0 * s));
    double dsig = s2 * (30.0 + s * (-60.0 + 30.0 * s));
    double ddsig = s * (60.0 + s * (-180.0 + 120.0 * s));
    double P = p + q * t;
    double one = 1.0 - sig;
    double a0 = one * P;
    double a1 = one * q - (dsig * inv) * P;
    double a2 = -((ddsig * inv * inv) * P) - 2.0 * ((dsig * inv) * q);
    *d0 = on ? a0 : 0.0;
    *d1 = on ? a1 : 0.0;
    *d2 = on ? a2 : 0.0;
}

/* the start-up trajectory (design.startup.StartUp.step): Z[st] the sample count, Z[st + 1],
   Z[st + 2] theta_d(0), theta_d'(0) captured at count 0 */
static void op_start_shape(RowsR reg, int n, const double *par, RowsR Z, int st)
{
    double T = par[0], h = par[1];
    double inv = 1.0 / T;
    double *r = RD(r), *rd = RD(r_dot), *rdd = RD(r_ddot);
    for (int j = 0; j < TILE; j++) {
        double count = Z[st][j];
        int first = count == 0.0;
        double r0 = first ? r[j] : Z[st + 1][j];
        double rd0 = first ? rd[j] : Z[st + 2][j];
        double d0, d1, d2;
        blend(count * h, inv, r0, rd0, &d0, &d1, &d2);
        r[j] = r[j] - d0;
        rd[j] = rd[j] - d1;
        rdd[j] = rdd[j] - d2;
        Z[st][j] = count + 1.0;
        Z[st + 1][j] = r0;
        Z[st + 2][j] = rd0;
    }
}

/* the blend of the reference's jumps (design.startup.StartUp._jump_step): Z[st..st+5] = seen,
   the count since the jump, p, q, r and r_dot of the sample before */
static void op_jump_shape(RowsR reg, int n, const double *par, RowsR Z, int st)
{
    double T = par[0], h = par[1], tol = par[2];
    double inv = 1.0 / T;
    double half = 0.5 * h;
    double *r = RD(r), *rd = RD(r_dot), *rdd = RD(r_ddot);
    for (int j = 0; j < TILE; j++) {
        double seen = Z[st][j], count = Z[st + 1][j], p = Z[st + 2][j], q = Z[st + 3][j];
        double rj = r[j], rdj = rd[j];
        double pred = Z[st + 4][j] + half * (Z[st + 5][j] + rdj);
        double jump = seen != 0.0 ? rj - pred : 0.0;
        int isnew = fabs(jump) > tol;
        double c0, c1, c2;
        blend(count * h, inv, p, q, &c0, &c1, &c2);
        p = isnew ? c0 + jump : p;
        q = isnew ? c1 : q;
        count = isnew ? 0.0 : count;
        double d0, d1, d2;
        blend(count * h, inv, p, q, &d0, &d1, &d2);
        r[j] = rj - d0;
        rd[j] = rdj - d1;
        rdd[j] = rdd[j] - d2;
        Z[st][j] = 1.0;
        Z[st + 1][j] = count + 1.0;
        Z[st + 2][j] = p;
        Z[st + 3][j] = q;
        Z[st + 4][j] = rj;
        Z[st + 5][j] = rdj;
    }
}

/* dst += sum_l C_l w_l; w+_i = sum_l Ad_il w_l + Bd_i r_ddot (design.inverse, the model-inverse
   feedforward's filter on r_ddot; sums left to right) */
static void op_ref_filter(RowsR reg, int n, const double *par, RowsR Z, int st, int nw, int dst, RowsR acc)
{
    const double *C = par, *A = par + nw, *B = par + nw + nw * nw;
    double *out = reg[dst];
    for (int l = 0; l < nw; l++) {
        double c = C[l];
        for (int j = 0; j < TILE; j++)
            out[j] = out[j] + Z[st + l][j] * c;
    }
    for (int i = 0; i < nw; i++) {
        double *wi = acc[2 + i];
        double a0 = A[i * nw];
        for (int j = 0; j < TILE; j++)
            wi[j] = Z[st][j] * a0;
        for (int l = 1; l < nw; l++) {
            double a = A[i * nw + l];
            for (int j = 0; j < TILE; j++)
                wi[j] = wi[j] + Z[st + l][j] * a;
        }
        double b = B[i];
        for (int j = 0; j < TILE; j++)
            wi[j] = wi[j] + RD(r_ddot)[j] * b;
    }
    for (int i = 0; i < nw; i++)
        for (int j = 0; j < TILE; j++)
            Z[st + i][j] = acc[2 + i][j];
}

static inline double clip(double x, double lo, double hi)
{
    x = x < lo ? lo : x;  /* numpy.clip: NaN stays NaN */
    return x > hi ? hi : x;
}

/* alpha_hat after the measurement update with theta_m, projected (design.adaptive._update_only) */
static void op_ekf_update(RowsR reg, int n, const double *par, RowsR Z, int st, int dst)
{
    double R = par[0], lo = par[1], hi = par[2], a0 = par[3];
    for (int j = 0; j < TILE; j++) {
        double Sg = Z[st + 3][j] + R;
        double al = Z[st + 2][j] + (Z[st + 5][j] / Sg) * (RD(theta_m)[j] - Z[st][j]);
        al = fabs(al) < INFINITY ? al : a0;
        reg[dst][j] = clip(al, lo, hi);
    }
}

/* one sample of the alpha estimator with the held torque (design.adaptive._ekf_step) */
static void op_ekf_step(RowsR reg, int n, const double *par, RowsR Z, int st, int src)
{
    const double *tq = reg[src >= 0 ? src : REG_tau];
    double R = par[0], lo = par[1], hi = par[2], a0 = par[3], v0 = par[4];
    double h = par[5], J = par[6], a = par[7], b = par[8], c = par[9], q22 = par[10], q33 = par[11];
    double h2 = 2.0 * h, hh = h * h, nb = -b;
    double *s0 = Z[st], *s1 = Z[st + 1], *s2 = Z[st + 2], *s3 = Z[st + 3], *s4 = Z[st + 4];
    double *s5 = Z[st + 5], *s6 = Z[st + 6], *s7 = Z[st + 7], *s8 = Z[st + 8];
    for (int j = 0; j < TILE; j++) {
        double th = s0[j], om = s1[j], al = s2[j];
        double P11 = s3[j], P12 = s4[j], P13 = s5[j], P22 = s6[j], P23 = s7[j], P33 = s8[j];
        double Sg = P11 + R;
        double k1 = P11 / Sg, k2 = P12 / Sg, k3 = P13 / Sg;
        double y = RD(theta_m)[j] - th;
        th = th + k1 * y;
        om = om + k2 * y;
        al = al + k3 * y;
        double Q11 = P11 - k1 * P11, Q12 = P12 - k1 * P12, Q13 = P13 - k1 * P13;
        double Q22 = P22 - k2 * P12, Q23 = P23 - k2 * P13, Q33 = P33 - k3 * P13;
        int bad = !((fabs(al) < INFINITY) & (fabs(th) < INFINITY) & (fabs(om) < INFINITY));
        al = clip(al, lo, hi);
        double e = vexp(-al * om);
        double d = a + b * e + c * om;
        double d_om = c - b * al * e;
        double d_al = nb * om * e;
        double f22 = 1.0 + h * d_om / J;
        double f23 = h * d_al / J;
        double o0 = th + h * om;
        double o1 = om + h * (tq[j] + d) / J;
        double o3 = Q11 + h2 * Q12 + hh * Q22;
        double o4 = f22 * (Q12 + h * Q22) + f23 * (Q13 + h * Q23);
        double o5 = Q13 + h * Q23;
        double o6 = f22 * f22 * Q22 + 2.0 * f22 * f23 * Q23 + f23 * f23 * Q33 + q22;
        double o7 = f22 * Q23 + f23 * Q33;
        double o8 = Q33 + q33;
        int fin = (fabs(o0) < INFINITY) & (fabs(o1) < INFINITY) & (fabs(al) < INFINITY)
                  & (fabs(o3) < INFINITY) & (fabs(o4) < INFINITY) & (fabs(o5) < INFINITY)
                  & (fabs(o6) < INFINITY) & (fabs(o7) < INFINITY) & (fabs(o8) < INFINITY);
        bad = bad | !fin;
        s0[j] = bad ? 0.0 : o0;
        s1[j] = bad ? 0.0 : o1;
        s2[j] = bad ? a0 : al;
        s3[j] = bad ? 1e-6 : o3;
        s4[j] = bad ? 0.0 : o4;
        s5[j] = bad ? 0.0 : o5;
        s6[j] = bad ? 1e-6 : o6;
        s7[j] = bad ? 0.0 : o7;
        s8[j] = bad ? v0 : o8;
    }
}

/* Run ops code[p0:p1] (rows of CODE_WIDTH ints) on the tile's registers and states. */
static void program(const i64 *code, i64 p0, i64 p1, const double *par, Rows reg, int n, RowsR Z,
                    RowsR m, RowsR acc)
{
    for (i64 q = p0; q < p1; q++) {
        const i64 *c = code + q * CODE_WIDTH;
        int op = (int)c[0], r0 = (int)c[1], r1 = (int)c[2], r2 = (int)c[3];
        const double *pp = par + c[4];
        int st = (int)c[5], i0 = (int)c[6], i1 = (int)c[7];
        switch (op) {
        case OP_surface: op_surface(reg, n, pp); break;
        case OP_fused: op_fused(reg, n, pp, i0, r0, i1, m, acc); break;
        case OP_estimate: op_estimate(reg, n, pp, i0, r0, r2, m, acc); break;
        case OP_weights: op_weights(reg, n, pp, i0, r0, i1, m, acc); break;
        case OP_smc_printed: op_smc_printed(reg, n, pp); break;
        case OP_smc_equivalent: op_smc_equivalent(reg, n, pp); break;
        case OP_hinf_static: op_hinf_static(reg, n, pp, i0); break;
        case OP_hinf_synthesised: op_hinf_synthesised(reg, n, pp, Z, st, i0); break;
        case OP_hybrid: op_hybrid(reg, n); break;
        case OP_copy: op_copy(reg, n, r0, r2); break;
        case OP_add: op_add(reg, n, r0, r1, r2); break;
        case OP_observer_begin: op_observer_begin(reg, n, Z, st); break;
        case OP_observer_end: op_observer_end(reg, n, pp, Z, i0, r0); break;
        case OP_lti: op_lti(reg, n, pp, Z, st, i0, r2, acc); break;
        case OP_feedforward: op_feedforward(reg, n, pp, r0, r2); break;
        case OP_feedforward_midrange: op_feedforward_midrange(reg, n, pp, r2); break;
        case OP_ekf_update: op_ekf_update(reg, n, pp, Z, i0, r2); break;
        case OP_ekf_step: op_ekf_step(reg, n, pp, Z, i0, r0); break;
        case OP_ref_filter: op_ref_filter(reg, n, pp, Z, st, i0, r2, acc); break;
        case OP_start_shape: op_start_shape(reg, n, pp, Z, st); break;
        case OP_jump_shape: op_jump_shape(reg, n, pp, Z, st); break;
        default: break;
        }
    }
}

/* ------------------------------------------------------------------ the plant step */
/* Y = P X over the tile, one plant (rows of exp(hL), the half-step row, outputs, checks): each
   entry sum_l P_il X_lj summed l = 0, 1, ... with one fused multiply-add per term (OpenBLAS's
   order); two rows and four terms per pass over the tile (fewer loads and stores, the same
   operations). */
#if defined(__AVX512F__) && TILE % 32 == 0
#include <immintrin.h>
/* linear with the sums in registers: four vectors of eight runs per row, every term of a row
   before its store (the same fused multiply-adds in the same order as the loop below) */
static void linear(const double *P, int rows, int nx, RowsR X, RowsR Y, int n)
{
    int i = 0;
    for (; i + 1 < rows; i += 2) {
        const double *p = P + i * nx, *q = p + nx;
        for (int c = 0; c < TILE; c += 32) {
            __m512d p0 = _mm512_set1_pd(p[0]), q0 = _mm512_set1_pd(q[0]);
            const double *x = X[0] + c;
            __m512d x0 = _mm512_loadu_pd(x), x1 = _mm512_loadu_pd(x + 8), x2 = _mm512_loadu_pd(x + 16),
                    x3 = _mm512_loadu_pd(x + 24);
            __m512d y0 = _mm512_mul_pd(p0, x0), y1 = _mm512_mul_pd(p0, x1), y2 = _mm512_mul_pd(p0, x2),
                    y3 = _mm512_mul_pd(p0, x3);
            __m512d z0 = _mm512_mul_pd(q0, x0), z1 = _mm512_mul_pd(q0, x1), z2 = _mm512_mul_pd(q0, x2),
                    z3 = _mm512_mul_pd(q0, x3);
            for (int l = 1; l < nx; l++) {
                __m512d pl = _mm512_set1_pd(p[l]), ql = _mm512_set1_pd(q[l]);
                x = X[l] + c;
                x0 = _mm512_loadu_pd(x);
                x1 = _mm512_loadu_pd(x + 8);
                x2 = _mm512_loadu_pd(x + 16);
                x3 = _mm512_loadu_pd(x + 24);
                y0 = _mm512_fmadd_pd(pl, x0, y0);
                y1 = _mm512_fmadd_pd(pl, x1, y1);
                y2 = _mm512_fmadd_pd(pl, x2, y2);
                y3 = _mm512_fmadd_pd(pl, x3, y3);
                z0 = _mm512_fmadd_pd(ql, x0, z0);
                z1 = _mm512_fmadd_pd(ql, x1, z1);
                z2 = _mm512_fmadd_pd(ql, x2, z2);
                z3 = _mm512_fmadd_pd(ql, x3, z3);
            }
            double *y = Y[i] + c, *z = Y[i + 1] + c;
            _mm512_storeu_pd(y, y0);
            _mm512_storeu_pd(y + 8, y1);
            _mm512_storeu_pd(y + 16, y2);
            _mm512_storeu_pd(y + 24, y3);
            _mm512_storeu_pd(z, z0);
            _mm512_storeu_pd(z + 8, z1);
            _mm512_storeu_pd(z + 16, z2);
            _mm512_storeu_pd(z + 24, z3);
        }
    }
    for (; i < rows; i++) {
        const double *p = P + i * nx;
        for (int c = 0; c < TILE; c += 32) {
            __m512d p0 = _mm512_set1_pd(p[0]);
            const double *x = X[0] + c;
            __m512d y0 = _mm512_mul_pd(p0, _mm512_loadu_pd(x)), y1 = _mm512_mul_pd(p0, _mm512_loadu_pd(x + 8)),
                    y2 = _mm512_mul_pd(p0, _mm512_loadu_pd(x + 16)), y3 = _mm512_mul_pd(p0, _mm512_loadu_pd(x + 24));
            for (int l = 1; l < nx; l++) {
                __m512d pl = _mm512_set1_pd(p[l]);
                x = X[l] + c;
                y0 = _mm512_fmadd_pd(pl, _mm512_loadu_pd(x), y0);
                y1 = _mm512_fmadd_pd(pl, _mm512_loadu_pd(x + 8), y1);
                y2 = _mm512_fmadd_pd(pl, _mm512_loadu_pd(x + 16), y2);
                y3 = _mm512_fmadd_pd(pl, _mm512_loadu_pd(x + 24), y3);
            }
            double *y = Y[i] + c;
            _mm512_storeu_pd(y, y0);
            _mm512_storeu_pd(y + 8, y1);
            _mm512_storeu_pd(y + 16, y2);
            _mm512_storeu_pd(y + 24, y3);
        }
    }
}
#else
static void linear(const double *P, int rows, int nx, RowsR X, RowsR Y, int n)
{
    int i = 0;
    for (; i + 1 < rows; i += 2) {
        const double *p = P + i * nx, *q = p + nx;
        double *restrict y = Y[i], *restrict z = Y[i + 1];
        for (int j = 0; j < TILE; j++) {
            y[j] = p[0] * X[0][j];
            z[j] = q[0] * X[0][j];
        }
        int l = 1;
        for (; l + 3 < nx; l += 4) {
            double p0 = p[l], p1 = p[l + 1], p2 = p[l + 2], p3 = p[l + 3];
            double q0 = q[l], q1 = q[l + 1], q2 = q[l + 2], q3 = q[l + 3];
            const double *x0 = X[l], *x1 = X[l + 1], *x2 = X[l + 2], *x3 = X[l + 3];
            for (int j = 0; j < TILE; j++) {
                y[j] = fma(p3, x3[j], fma(p2, x2[j], fma(p1, x1[j], fma(p0, x0[j], y[j]))));
                z[j] = fma(q3, x3[j], fma(q2, x2[j], fma(q1, x1[j], fma(q0, x0[j], z[j]))));
            }
        }
        for (; l < nx; l++) {
            double pl = p[l], ql = q[l];
            const double *x = X[l];
            for (int j = 0; j < TILE; j++) {
                y[j] = fma(pl, x[j], y[j]);
                z[j] = fma(ql, x[j], z[j]);
            }
        }
    }
    for (; i < rows; i++) {
        const double *p = P + i * nx;
        double *restrict y = Y[i];
        for (int j = 0; j < TILE; j++)
            y[j] = p[0] * X[0][j];
        for (int l = 1; l < nx; l++) {
            double pl = p[l];
            const double *x = X[l];
            for (int j = 0; j < TILE; j++)
                y[j] = fma(pl, x[j], y[j]);
        }
    }
}

#endif

/* Y = P X with each run's own P (Pt rows i * nx + l), the same order */
static void linear_per_run(RowsR Pt, int rows, int nx, RowsR X, RowsR Y, int n)
{
    for (int i = 0; i < rows; i++) {
        double *restrict y = Y[i];
        const double *p0 = Pt[i * nx];
        for (int j = 0; j < TILE; j++)
            y[j] = p0[j] * X[0][j];
        for (int l = 1; l < nx; l++) {
            const double *p = Pt[i * nx + l], *x = X[l];
            for (int j = 0; j < TILE; j++)
                y[j] = fma(p[j], x[j], y[j]);
        }
    }
}

static void products(const double *P1, RowsR Pt, int per_run, int rows, int nx, RowsR X, RowsR Y, int n)
{
    if (per_run)
        linear_per_run(Pt, rows, nx, X, Y, n);
    else
        linear(P1, rows, nx, X, Y, n);
}

/* One ETDRK4 step of the tile (design.expint._stepper), from X with Y = P X, into Xout: the four
   forcing evaluations (tau + a) + b exp(-alpha y) (DisturbanceParams.held_forcing's order) into
   w's rows N(x_n), N(a) + N(b), N(c), then x+ = exp(hL) x + W w (W w in BLAS's order).
   One plant: W1 (nx, 3) and sh1 = [s_half, q_half - s_half, 2 s_half]; per run: Wt (rows
   i * 3 + k) and sh (3 rows). */
static void advance(RowsR X, RowsR Y, RowsR Xout, int nx, int sel, int per_run, const double *W1,
                    const double *sh1, RowsR Wt, RowsR sh, const double *na, double b, const double *tpa,
                    RowsR w)
{
    const double *yh = Y[nx], *ys = Y[sel], *xs = X[sel];
    if (b == 0.0) {  /* no exponential: every stage forcing is tau + a */
        for (int j = 0; j < TILE; j++) {
            w[0][j] = tpa[j];
            w[1][j] = tpa[j] + tpa[j];
            w[2][j] = tpa[j];
        }
    } else if (per_run) {
        for (int j = 0; j < TILE; j++) {
            double tp = tpa[j], nj = na[j], s = sh[0][j], ch = sh[1][j], tsh = sh[2][j];
            double f0 = vexp(xs[j] * nj) * b + tp;                          /* N(x_n) */
            double f1 = vexp((yh[j] + f0 * s) * nj) * b + tp;               /* N(a) */
            double f3 = vexp((f1 * s + yh[j]) * nj) * b + tp;               /* N(b) */
            double f2 = vexp(((ys[j] + f0 * ch) + f3 * tsh) * nj) * b + tp; /* N(c) */
            w[0][j] = f0;
            w[1][j] = f1 + f3;
            w[2][j] = f2;
        }
    } else {
        double s = sh1[0], ch = sh1[1], tsh = sh1[2];
        for (int j = 0; j < TILE; j++) {
            double tp = tpa[j], nj = na[j];
            double f0 = vexp(xs[j] * nj) * b + tp;
            double f1 = vexp((yh[j] + f0 * s) * nj) * b + tp;
            double f3 = vexp((f1 * s + yh[j]) * nj) * b + tp;
            double f2 = vexp(((ys[j] + f0 * ch) + f3 * tsh) * nj) * b + tp;
            w[0][j] = f0;
            w[1][j] = f1 + f3;
            w[2][j] = f2;
        }
    }
    for (int i = 0; i < nx; i++) {
        const double *y = Y[i];
        double *restrict xo = Xout[i];
        if (per_run) {
            const double *a0 = Wt[3 * i], *a1 = Wt[3 * i + 1], *a2 = Wt[3 * i + 2];
            for (int j = 0; j < TILE; j++)
                xo[j] = fma(a2[j], w[2][j], fma(a1[j], w[1][j], a0[j] * w[0][j])) + y[j];
        } else {
            double a0 = W1[3 * i], a1 = W1[3 * i + 1], a2 = W1[3 * i + 2];
            for (int j = 0; j < TILE; j++)
                xo[j] = fma(a2, w[2][j], fma(a1, w[1][j], a0 * w[0][j])) + y[j];
        }
    }
}

/* ------------------------------------------------------------------ one tile over a chunk */
typedef struct {
    /* the batch (numpy arrays, C order) */
    i64 nx, rows, nz, nb, nn;
    const double *P1, *W1, *sh1, *Pc, *Wc, *shc;
    i64 per_run, sel, n_sub;
    const double *neg_alpha;
    double a, b, fa, fb;
    i64 use_filter;
    const double *noise;
    i64 noise_kind;
    const i64 *jidx;
    const double *r, *rd, *rdd;
    double *XB, *Y, *yf, *thprev, *Z;
    uint8_t *active;
    i64 *kdiv;
    double *xfinal, *R_out, *R_m;
} Batch;

typedef struct {
    Rows reg, acc, m, w, X0, X1, Xs, Y, Z, xf, nz, Pt, Wt, sh;
    double tpa[TILE], yf[TILE], th[TILE], na[TILE];
    uint8_t act[TILE];
    i64 kd[TILE];
} Tile;

static Rows rows_alloc(i64 count) { return (Rows)calloc((size_t)(count > 0 ? count : 1), sizeof(double[TILE])); }

static void clear_rows(Rows a, i64 count, int n)
{
    for (i64 i = 0; i < count; i++)
        for (int j = n; j < TILE; j++)
            a[i][j] = 0.0;
}

/* a tile of n < TILE runs: the columns past n hold a plant at rest, not a run (act = 0; the
   vector loops run over all TILE columns, with a trip count the compiler knows) */
static void clear_tail(Tile *t, const Batch *B, int n)
{
    i64 nx = B->nx;
    Rows all[] = {t->X0, t->X1, t->Xs, t->Y, t->Z, t->xf};
    i64 cnt[] = {nx, nx, nx, B->rows, B->nz, nx};
    for (int q = 0; q < 6; q++)
        clear_rows(all[q], cnt[q], n);
    clear_rows(t->nz, B->noise_kind ? B->nn : 1, n);
    if (B->per_run) {
        clear_rows(t->Pt, B->rows * nx, n);
        clear_rows(t->Wt, nx * 3, n);
        clear_rows(t->sh, 3, n);
    }
    for (int j = n; j < TILE; j++) {
        t->yf[j] = t->th[j] = t->na[j] = 0.0;
        t->act[j] = 0;
        t->kd[j] = -1;
    }
}

static void get_rows(Rows dst, const double *src, i64 count, i64 nb, i64 c0, int n)
{
    for (i64 i = 0; i < count; i++)
        for (int j = 0; j < n; j++)
            dst[i][j] = src[i * nb + c0 + j];
}

static void put_rows(double *dst, Rows src, i64 count, i64 nb, i64 c0, int n)
{
    for (i64 i = 0; i < count; i++)
        for (int j = 0; j < n; j++)
            dst[i * nb + c0 + j] = src[i][j];
}

/* the divergence check of sample k and the parking (design.simulate._Divergence): a run fails
   when a check row of Y is not within [-1, 1] (NaN fails); parked runs get a zero state and zero
   rows. Returns the count of parked runs. */
static int check_state(i64 k, const Batch *B, Tile *t, Rows X, Rows Xprev, int n, int n_off)
{
    int nx = (int)B->nx, rows = (int)B->rows, bad = 0;
    const double *c0 = t->Y[nx + 4], *c1 = t->Y[nx + 5], *c2 = t->Y[nx + 6];
    for (int j = 0; j < TILE; j++) {  /* the columns past n are not runs: act = 0 there */
        int ok = (fabs(c0[j]) <= 1.0) & (fabs(c1[j]) <= 1.0) & (fabs(c2[j]) <= 1.0);
        bad += !(ok | !t->act[j]);
    }
    if (bad)
        for (int j = 0; j < n; j++) {
            int ok = (fabs(c0[j]) <= 1.0) & (fabs(c1[j]) <= 1.0) & (fabs(c2[j]) <= 1.0);
            if (t->act[j] && !ok) {
                t->kd[j] = k;
                for (int i = 0; i < nx; i++)
                    t->xf[i][j] = k > 0 ? Xprev[i][j] : X[i][j];
                t->act[j] = 0;
                n_off++;
            }
        }
    if (n_off)  /* parked runs: at rest */
        for (int j = 0; j < n; j++)
            if (!t->act[j]) {
                for (int i = 0; i < nx; i++)
                    X[i][j] = 0.0;
                for (int i = 0; i < rows; i++)
                    t->Y[i][j] = 0.0;
            }
    if (n < TILE) {  /* the columns past n: at rest too */
        clear_rows(X, nx, n);
        clear_rows(t->Y, rows, n);
    }
    return n_off;
}

/* zero torque for parked runs; a run whose torque is not finite fails at sample k */
static int check_torque(i64 k, const Batch *B, Tile *t, Rows X, int n, int n_off)
{
    double *tau = t->reg[REG_tau];
    if (n_off || n < TILE)
        for (int j = 0; j < TILE; j++)
            tau[j] = t->act[j] ? tau[j] : 0.0;
    int bad = 0;
    for (int j = 0; j < TILE; j++)
        bad += !(fabs(tau[j]) < INFINITY);
    if (bad)
        for (int j = 0; j < n; j++)
            if (!(fabs(tau[j]) < INFINITY)) {
                t->kd[j] = k;
                for (int i = 0; i < B->nx; i++)
                    t->xf[i][j] = X[i][j];
                t->act[j] = 0;
                n_off++;
                tau[j] = 0.0;
            }
    return n_off;
}

/* theta_m, theta_dot_m (design.simulate._Sensor) and the reference into the registers */
static void sensor(i64 k, const Batch *B, Tile *t, Rows X, int n)
{
    Rows reg = t->reg;
    double *thm = RD(theta_m), *tdm = RD(theta_dot_m);
    if (B->noise_kind == 1) {
        const double *nz = t->nz[B->jidx[k]];
        for (int j = 0; j < TILE; j++)
            thm[j] = X[0][j] + nz[j];
    } else {
        for (int j = 0; j < TILE; j++)
            thm[j] = X[0][j];
    }
    if (!B->use_filter) {
        for (int j = 0; j < TILE; j++)
            tdm[j] = X[B->sel][j];
    } else if (k > 0) {
        double fa = B->fa, fb = B->fb;
        for (int j = 0; j < TILE; j++) {
            t->yf[j] = t->yf[j] * fa + (thm[j] - t->th[j]) * fb;
            tdm[j] = t->yf[j];
        }
    } else {
        for (int j = 0; j < TILE; j++)
            tdm[j] = t->yf[j];
    }
    double rk = B->r[k], rdk = B->rd[k], rddk = B->rdd[k];
    for (int j = 0; j < TILE; j++) {
        t->th[j] = thm[j];
        RD(r)[j] = rk;
        RD(r_dot)[j] = rdk;
        RD(r_ddot)[j] = rddk;
        RD(theta_dot_meas)[j] = tdm[j];
    }
}

static void run_tile(i64 k0, i64 k1, i64 n_steps, i64 rec, i64 rec_base, i64 c0, int n,
                     const i64 *code, i64 p0, i64 p1, const double *par, const Batch *B, Tile *t)
{
    int nx = (int)B->nx, rows = (int)B->rows;
    i64 nb = B->nb;
    int n_off = 0;
    for (int j = 0; j < n; j++)
        n_off += !t->act[j];
    Rows Xb[2] = {t->X0, t->X1};
    if (k0 == 0)
        products(B->P1, t->Pt, (int)B->per_run, rows, nx, Xb[0], t->Y, n);
    double *tau = t->reg[REG_tau];
    for (i64 k = k0; k < k1; k++) {
        Rows X = Xb[k % 2], Xprev = Xb[(k + 1) % 2];
        n_off = check_state(k, B, t, X, Xprev, n, n_off);
        sensor(k, B, t, X, n);
        program(code, p0, p1, par, t->reg, n, t->Z, t->m, t->acc);
        if (B->noise_kind == 2) {
            const double *nz = t->nz[B->jidx[k]];
            for (int j = 0; j < TILE; j++)
                tau[j] = tau[j] + nz[j];
        }
        n_off = check_torque(k, B, t, X, n, n_off);
        for (int j = 0; j < TILE; j++)
            t->tpa[j] = tau[j] + B->a;  /* the hold: tau + a of the forcing */
        if (k % rec == 0) {
            i64 jr = k / rec - rec_base;
            double *ro = B->R_out + jr * 3 * nb + c0, *rm = B->R_m + jr * 2 * nb + c0;
            for (int j = 0; j < n; j++) {
                ro[j] = t->Y[nx + 1][j];
                ro[nb + j] = t->Y[nx + 2][j];
                ro[2 * nb + j] = t->Y[nx + 3][j];
                rm[j] = t->reg[REG_theta_dot_meas][j];
                rm[nb + j] = tau[j];
            }
        }
        if (k == n_steps)
            break;
        /* ETDRK4 over the sample, with sub-steps (each from the Y of its start); the state of
           k - 1 is no longer needed, so its buffer takes the result */
        for (i64 q = 0; q < B->n_sub; q++) {
            if (q == 0) {
                advance(X, t->Y, Xprev, nx, (int)B->sel, (int)B->per_run, B->W1, B->sh1, t->Wt, t->sh, t->na, B->b,
                        t->tpa, t->w);
            } else {
                products(B->P1, t->Pt, (int)B->per_run, rows, nx, t->Xs, t->Y, n);
                advance(t->Xs, t->Y, Xprev, nx, (int)B->sel, (int)B->per_run, B->W1, B->sh1, t->Wt, t->sh, t->na,
                        B->b, t->tpa, t->w);
            }
            if (q < B->n_sub - 1)
                for (int i = 0; i < nx; i++)
                    memcpy(t->Xs[i], Xprev[i], sizeof(double) * (size_t)n);
        }
        products(B->P1, t->Pt, (int)B->per_run, rows, nx, Xprev, t->Y, n);
    }
}

/* Advance every tile over samples k0 .. k1 - 1 (design/kernels/loop.py documents the arrays).
   Returns 0, or -1 if memory ran out. */
int kernel_run_chunk(i64 k0, i64 k1, i64 n_steps, i64 rec, i64 rec_base, const i64 *tiles, i64 n_tiles,
                     const i64 *code, const double *par, const i64 *prog, i64 max_rules, const Batch *B)
{
    i64 nx = B->nx, rows = B->rows, nz = B->nz, nb = B->nb;
    Tile t;
    t.reg = rows_alloc(N_REGISTERS);
    t.acc = rows_alloc(4 + nz);
    t.m = rows_alloc(max_rules + 2);
    t.w = rows_alloc(3);
    t.X0 = rows_alloc(nx);
    t.X1 = rows_alloc(nx);
    t.Xs = rows_alloc(nx);
    t.Y = rows_alloc(rows);
    t.Z = rows_alloc(nz);
    t.xf = rows_alloc(nx);
    t.nz = rows_alloc(B->noise_kind ? B->nn : 1);
    t.Pt = rows_alloc(B->per_run ? rows * nx : 1);
    t.Wt = rows_alloc(B->per_run ? nx * 3 : 1);
    t.sh = rows_alloc(B->per_run ? 3 : 1);
    int fail = !(t.reg && t.acc && t.m && t.w && t.X0 && t.X1 && t.Xs && t.Y && t.Z && t.xf && t.nz && t.Pt
                 && t.Wt && t.sh);
    for (i64 q = 0; q < n_tiles && !fail; q++) {
        i64 c0 = tiles[3 * q], c1 = tiles[3 * q + 1], blk = tiles[3 * q + 2];
        int n = (int)(c1 - c0);
        if (n < TILE)
            clear_tail(&t, B, n);
        get_rows(t.X0, B->XB, nx, nb, c0, n);
        get_rows(t.X1, B->XB + nx * nb, nx, nb, c0, n);
        get_rows(t.Y, B->Y, rows, nb, c0, n);
        get_rows(t.Z, B->Z, nz, nb, c0, n);
        get_rows(t.xf, B->xfinal, nx, nb, c0, n);
        for (int j = 0; j < n; j++) {
            t.yf[j] = B->yf[c0 + j];
            t.th[j] = B->thprev[c0 + j];
            t.na[j] = B->neg_alpha[c0 + j];
            t.act[j] = B->active[c0 + j];
            t.kd[j] = B->kdiv[c0 + j];
        }
        if (B->noise_kind)
            get_rows(t.nz, B->noise, B->nn, nb, c0, n);
        if (B->per_run) {
            get_rows(t.Pt, B->Pc, rows * nx, nb, c0, n);
            get_rows(t.Wt, B->Wc, nx * 3, nb, c0, n);
            get_rows(t.sh, B->shc, 3, nb, c0, n);
        }
        run_tile(k0, k1, n_steps, rec, rec_base, c0, n, code, prog[2 * blk], prog[2 * blk + 1], par, B, &t);
        put_rows(B->XB, t.X0, nx, nb, c0, n);
        put_rows(B->XB + nx * nb, t.X1, nx, nb, c0, n);
        put_rows(B->Y, t.Y, rows, nb, c0, n);
        put_rows(B->Z, t.Z, nz, nb, c0, n);
        put_rows(B->xfinal, t.xf, nx, nb, c0, n);
        for (int j = 0; j < n; j++) {
            B->yf[c0 + j] = t.yf[j];
            B->thprev[c0 + j] = t.th[j];
            B->active[c0 + j] = t.act[j];
            B->kdiv[c0 + j] = t.kd[j];
        }
    }
    Rows all[] = {t.reg, t.acc, t.m, t.w, t.X0, t.X1, t.Xs, t.Y, t.Z, t.xf, t.nz, t.Pt, t.Wt, t.sh};
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        free(all[i]);
    return fail ? -1 : 0;
}
