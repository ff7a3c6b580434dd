/* VacuumBot rollout and its adjoint, compiled: the same arithmetic as fast_rollout.py's numpy path.
 *
 * Loaded with ctypes (robots/vacuumbot/native.py); no Python headers are used. Every constant of the
 * dynamics comes from Python in `params` so the model has one definition:
 *
 *   params[0] arm spring (1/s^2)     params[1] gravity (px/s^2)    params[2] friction (1/s)
 *   params[3] floor tolerance (px)   params[4] min floor angle     params[5] max floor angle
 *   params[6..8]  control scale      params[9..14] state low       params[15..20] state high
 *
 * Arrays are C-contiguous float64 (uint8 for `active`):
 *   initial (B, 6), controls (B, T, 3), dt (B), decay (B) = exp(-friction dt), active (B, T),
 *   states (B, T + 1, 6).
 * The backward pass takes C stacked cotangents on the states, grad_states (C, B, T + 1, 6), and writes
 * grad_controls (C, B, T, 3) and grad_dt (C, B). It recomputes each step's branch flags from the stored
 * states with the same operations as the forward pass, so they agree exactly.
 *
 * Build with -ffp-contract=off so no multiply-add is fused (the numpy path never fuses either).
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    /* intermediates of one step of one trajectory */
    int air, spring_on, cap;
    int vkeep[3], pkeep[3], vlive[3];
    double a[3], spring, v3[3], p2[3];
} step_t;

static double dmax(double x, double y) { return x > y ? x : y; }
static double dmin(double x, double y) { return x < y ? x : y; }

static void step(const double *s, const double *u, double dt, double decay, const double *params,
                 step_t *out)
{
    const double k_spring = params[0], gravity = params[1], floor_tol = params[3];
    const double min_floor = params[4], max_floor = params[5];
    const double *scale = params + 6, *low = params + 9, *high = params + 15;
    const double theta = s[1], y = s[2];
    double v1[3];
    int i;
    for (i = 0; i < 3; i++) out->a[i] = u[i] * scale[i];
    out->air = y > floor_tol;
    out->spring = k_spring * (dmax(min_floor - theta, 0.0) - dmax(theta - max_floor, 0.0));
    out->spring_on = (theta < min_floor) || (theta > max_floor);
    v1[0] = (s[3] + out->a[0] * dt) * decay;
    v1[1] = s[4] + (out->a[1] + out->spring) * dt;
    v1[2] = s[5] + (out->air ? -gravity : out->a[2]) * dt;
    for (i = 0; i < 3; i++) {
        const double vmax = high[3 + i];
        out->v3[i] = dmin(dmax(v1[i], -vmax), vmax);
        out->vkeep[i] = out->v3[i] == v1[i];
    }
    {
        const double landing = -2.0 * y / dt - s[5];
        out->cap = out->air && (landing > out->v3[2]);
        if (out->cap) out->v3[2] = landing;
    }
    for (i = 0; i < 3; i++) {
        const double p1 = s[i] + 0.5 * dt * (s[3 + i] + out->v3[i]);
        out->p2[i] = dmin(dmax(p1, low[i]), high[i]);
        out->pkeep[i] = out->p2[i] == p1;
        out->vlive[i] = !(((out->p2[i] <= low[i]) && (out->v3[i] < 0)) ||
                          ((out->p2[i] >= high[i]) && (out->v3[i] > 0)));
    }
    if (out->air && out->p2[2] <= 1e-9) out->vlive[2] = 0;
}

void vb_forward(int64_t batch, int64_t steps, const double *initial, const double *controls,
                const double *dt, const double *decay, const uint8_t *active, const double *params,
                double *states)
{
    int64_t b, k;
    int i;
    step_t st;
    for (b = 0; b < batch; b++) {
        double *traj = states + b * (steps + 1) * 6;
        memcpy(traj, initial + b * 6, 6 * sizeof(double));
        for (k = 0; k < steps; k++) {
            const double *s = traj + k * 6;
            double *next = traj + (k + 1) * 6;
            if (!active[b * steps + k]) {
                memcpy(next, s, 6 * sizeof(double));
                continue;
            }
            step(s, controls + (b * steps + k) * 3, dt[b], decay[b], params, &st);
            for (i = 0; i < 3; i++) {
                next[i] = st.p2[i];
                next[3 + i] = st.vlive[i] ? st.v3[i] : 0.0;
            }
        }
    }
}

void vb_backward(int64_t cotangents, int64_t batch, int64_t steps, const double *grad_states,
                 const double *states, const double *controls, const double *dt, const double *decay,
                 const uint8_t *active, const double *params, double *grad_controls, double *grad_dt)
{
    const double k_spring = params[0], gravity = params[1], friction = params[2];
    const double *scale = params + 6;
    int64_t c, b, k;
    int i;
    step_t st;
    memset(grad_controls, 0, (size_t)(cotangents * batch * steps * 3) * sizeof(double));
    for (b = 0; b < batch; b++) {
        const double *traj = states + b * (steps + 1) * 6;
        const double h = dt[b], dec = decay[b], friction_term = -friction * dec;
        double lam[8][6]; /* adjoint of state k + 1, one row per cotangent (at most 8) */
        double g_dt[8];
        if (cotangents > 8) return;
        for (c = 0; c < cotangents; c++) {
            const double *gs = grad_states + (c * batch + b) * (steps + 1) * 6;
            memcpy(lam[c], gs + steps * 6, 6 * sizeof(double));
            g_dt[c] = 0.0;
        }
        for (k = steps - 1; k >= 0; k--) {
            const double *s = traj + k * 6;
            const int act = active[b * steps + k];
            if (act) step(s, controls + (b * steps + k) * 3, h, dec, params, &st);
            for (c = 0; c < cotangents; c++) {
                double *l = lam[c];
                const double *gs = grad_states + (c * batch + b) * (steps + 1) * 6;
                if (act) {
                    double lam_p[3], half[3], lam_v3[3], lam_v1[3], prev[6], gd, capped;
                    for (i = 0; i < 3; i++) {
                        lam_p[i] = st.pkeep[i] ? l[i] : 0.0;
                        half[i] = 0.5 * h * lam_p[i];
                        lam_v3[i] = (st.vlive[i] ? l[3 + i] : 0.0) + half[i];
                    }
                    gd = 0.5 * (lam_p[0] * (s[3] + st.v3[0]) + lam_p[1] * (s[4] + st.v3[1]) +
                                lam_p[2] * (s[5] + st.v3[2]));
                    capped = st.cap ? lam_v3[2] : 0.0;
                    gd += capped * 2.0 * s[2] / (h * h);
                    lam_v3[2] = lam_v3[2] - capped;
                    for (i = 0; i < 3; i++) lam_v1[i] = st.vkeep[i] ? lam_v3[i] : 0.0;
                    prev[0] = lam_p[0];
                    prev[1] = lam_p[1];
                    prev[2] = lam_p[2] - 2.0 * capped / h;
                    prev[3] = lam_v1[0] * dec + half[0];
                    prev[4] = lam_v1[1] + half[1];
                    prev[5] = lam_v1[2] + half[2] - capped;
                    if (st.spring_on) prev[1] -= lam_v1[1] * h * k_spring;
                    {
                        double *gc = grad_controls + ((c * batch + b) * steps + k) * 3;
                        gc[0] = lam_v1[0] * dec * h * scale[0];
                        gc[1] = lam_v1[1] * h * scale[1];
                        gc[2] = st.air ? 0.0 : lam_v1[2] * h * scale[2];
                    }
                    gd += lam_v1[0] * (st.a[0] * dec + friction_term * (s[3] + st.a[0] * h));
                    gd += lam_v1[1] * (st.a[1] + st.spring);
                    gd += lam_v1[2] * (st.air ? -gravity : st.a[2]);
                    g_dt[c] += gd;
                    memcpy(l, prev, 6 * sizeof(double));
                }
                for (i = 0; i < 6; i++) l[i] += gs[k * 6 + i];
            }
        }
        for (c = 0; c < cotangents; c++) grad_dt[c * batch + b] = g_dt[c];
    }
}

/* ------------------------------------------------------------------------------------------------
 * The shooting planner's whole projected-Adam loop for VacuumBot (vadcli/optim/shooting.py's _optimise,
 * step for step), with the style network's forward and backward pass by hand, so an iteration costs
 * microseconds instead of the milliseconds of torch's per-operation overhead.
 *
 * The style network (vadcli/model/style_net.py): per waypoint h = elu(W1 f + b1); pooled
 * z = W2 [mean h; logsumexp h] + b2; kind 1 ("vad"): out = tanh(W3 elu(z) + b3), cost mean_d (out - e)^2;
 * kind 2 ("cost"): cost mean(z^2); kind 0: no style term. Weights are one flat array in the order
 * W1 (H1, F), b1, W2 (H2, 2 H1), b2[, W3 (3 M, H2), b3]. Features of waypoint n (1..T): the state scaled
 * by the state box, dust / world width, dt (F = 8). A kind "vad" network may be a stacked ensemble of
 * M members (vadcli.model.network.stack_members): its 3 M outputs are the members' VADs f_k, and the
 * cost is mean_d (mean_k f_k,d - e_d)^2 (combine 0) or mean_k mean_d (f_k,d - e_d)^2 (combine 1).
 * A stacked network's W2 and W3 are block-diagonal (member k's units only see member k's), and only
 * their blocks are read (the loops below, with M = 1, are the dense ones). The network block (spec) is
 * [kind, features, H1, H2, M, combine].
 *
 * config (doubles): [0] nominal dt, [1] log dt low, [2] log dt high, [3..5] control time exponents,
 *   [6..8] success projection weights, [9] learning rate, [10] dt learning rate, [11] penalty,
 *   [12] success margin, [13] relative tolerance, [14] claim radius, [15] arm length,
 *   [16] arm pivot height, [17] world width.
 * Each trajectory b runs alone (Adam's steps are per parameter, so results do not depend on the batch):
 * its first horizons[b] steps are active, the rest of the (B, T, 3) control arrays is padding.
 */
#define MAX_HIDDEN 256
#define MAX_MEMBERS 16

typedef struct {
    int64_t kind, features, h1, h2, members, combine;
    const double *w1, *b1, *w2, *b2, *w3, *b3;
} net_t;

typedef struct {
    const double *params, *config;
    net_t net;
    int64_t steps; /* T of the padded arrays (the workspace is sized for it) */
} problem_t;

typedef struct {
    /* per-trajectory workspace, sized for T steps */
    double *states, *applied, *cot, *grad_applied, *grad_g, *pre1, *h, *soft;
    double total[MAX_HIDDEN], z[MAX_HIDDEN], r[MAX_HIDDEN], out[3 * MAX_MEMBERS];
    step_t *tape;
} work_t;

static double sgn(double x) { return x > 0 ? 1.0 : (x < 0 ? -1.0 : 0.0); }
static double elu(double x) { return x > 0 ? x : expm1(x); }

static int net_from(const int64_t *spec, const double *weights, net_t *net)
{
    net->kind = spec[0];
    net->features = spec[1];
    net->h1 = spec[2];
    net->h2 = spec[3];
    net->members = spec[4];
    net->combine = spec[5];
    if (net->kind != 0 && (net->features != 8 || net->h1 > MAX_HIDDEN || net->h2 > MAX_HIDDEN ||
                           net->h1 < 1 || net->h2 < 1))
        return -1;
    if (net->members < 1 || net->members > MAX_MEMBERS || (net->kind != 1 && net->members != 1) ||
        net->combine < 0 || net->combine > 1)
        return -1;
    if (net->kind != 0 && (net->h1 % net->members != 0 || net->h2 % net->members != 0)) return -1;
    net->w1 = weights;
    net->b1 = net->w1 + net->h1 * net->features;
    net->w2 = net->b1 + net->h1;
    net->b2 = net->w2 + net->h2 * 2 * net->h1;
    net->w3 = net->b2 + net->h2;
    net->b3 = net->w3 + 3 * net->members * net->h2;
    return 0;
}

static int horizons_ok(int64_t batch, int64_t steps, const int64_t *horizons)
{
    int64_t b;
    for (b = 0; b < batch; b++)
        if (horizons[b] < 1 || horizons[b] > steps) return 0;
    return 1;
}

static int work_alloc(work_t *w, int64_t steps, int64_t h1)
{
    const int64_t n = steps + 1;
    w->states = malloc(sizeof(double) * (size_t)(n * 6));
    w->applied = malloc(sizeof(double) * (size_t)(steps * 3));
    w->cot = malloc(sizeof(double) * (size_t)(n * 6));
    w->grad_applied = malloc(sizeof(double) * (size_t)(steps * 3));
    w->grad_g = malloc(sizeof(double) * (size_t)(steps * 3));
    w->pre1 = malloc(sizeof(double) * (size_t)(steps * (h1 > 0 ? h1 : 1)));
    w->h = malloc(sizeof(double) * (size_t)(steps * (h1 > 0 ? h1 : 1)));
    w->soft = malloc(sizeof(double) * (size_t)(steps * (h1 > 0 ? h1 : 1)));
    w->tape = malloc(sizeof(step_t) * (size_t)steps);
    return (w->states && w->applied && w->cot && w->grad_applied && w->grad_g && w->pre1 && w->h &&
            w->soft && w->tape) ? 0 : -1;
}

static void work_free(work_t *w)
{
    free(w->states); free(w->applied); free(w->cot); free(w->grad_applied); free(w->grad_g);
    free(w->pre1); free(w->h); free(w->soft); free(w->tape);
}

static double dt_of(const double *config, double logit)
{
    const double sig = 1.0 / (1.0 + exp(-logit));
    return exp(config[1] + sig * (config[2] - config[1]));
}

static void scale_of(const double *config, double dt, double *scale)
{
    int c;
    for (c = 0; c < 3; c++) scale[c] = config[3 + c] == 0.0 ? 1.0 : pow(config[0] / dt, config[3 + c]);
}

/* The success value g of a final state and dg/d(x, theta, y). */
static double success(const double *config, const double *s, double dust, double *grad)
{
    const double radius = config[14], arm = config[15], pivot = config[16];
    const double x = s[0], theta = s[1], y = s[2];
    const double sn = sin(theta), cs = cos(theta);
    const double reach = (pivot + y) / sn;
    const int short_arm = reach < arm;
    const double ext = short_arm ? reach : arm;
    const double ex = x + ext * cs - dust, ey = y + pivot - ext * sn;
    const double gx = sgn(ex) / radius, gy = sgn(ey) / radius;
    const double dext_dtheta = short_arm ? -(pivot + y) * cs / (sn * sn) : 0.0;
    const double dext_dy = short_arm ? 1.0 / sn : 0.0;
    grad[0] = gx;
    grad[1] = gx * (dext_dtheta * cs - ext * sn) + gy * (-dext_dtheta * sn - ext * cs);
    grad[2] = gx * (dext_dy * cs) + gy * (1.0 - dext_dy * sn);
    return (fabs(ex) + fabs(ey)) / radius - 1.0;
}

/* Style cost of waypoints 1..n of w->states, keeping in w what the backward pass needs. */
static double style_forward(const problem_t *P, work_t *w, int64_t n, double dt, double dust,
                            const double *target)
{
    const net_t *net = &P->net;
    const double *params = P->params, *config = P->config;
    const double *low = params + 9, *high = params + 15;
    const int64_t h1 = net->h1, h2 = net->h2;
    double f[8], mean[MAX_HIDDEN], peak[MAX_HIDDEN], total[MAX_HIDDEN];
    double pooled[2 * MAX_HIDDEN], cost = 0.0;
    int64_t k, i, j;
    for (j = 0; j < h1; j++) {
        mean[j] = 0.0;
        peak[j] = -INFINITY;
        total[j] = 0.0;
    }
    f[6] = dust / config[17];
    f[7] = dt;
    for (k = 0; k < n; k++) {
        const double *s = w->states + (k + 1) * 6;
        double *hk = w->h + k * h1;
        for (i = 0; i < 6; i++) f[i] = (s[i] - low[i]) / (high[i] - low[i]);
        for (j = 0; j < h1; j++) {
            const double *row = net->w1 + j * 8;
            double a = net->b1[j];
            for (i = 0; i < 8; i++) a += row[i] * f[i];
            w->pre1[k * h1 + j] = a;
            hk[j] = elu(a);
            mean[j] += hk[j];
            if (hk[j] > peak[j]) peak[j] = hk[j];
        }
    }
    for (k = 0; k < n; k++)
        for (j = 0; j < h1; j++) {
            const double e = exp(w->h[k * h1 + j] - peak[j]);
            w->soft[k * h1 + j] = e;
            total[j] += e;
        }
    for (j = 0; j < h1; j++) {
        pooled[j] = mean[j] / (double)n;
        pooled[h1 + j] = peak[j] + log(total[j]);
        w->total[j] = total[j];
    }
    for (j = 0; j < h2; j++) {
        const double *row = net->w2 + j * 2 * h1;
        const int64_t first = (j / (h2 / net->members)) * (h1 / net->members), last = first + h1 / net->members;
        double a = net->b2[j];
        for (i = first; i < last; i++) a += row[i] * pooled[i]; /* the member's means */
        for (i = h1 + first; i < h1 + last; i++) a += row[i] * pooled[i]; /* and logsumexps */
        w->z[j] = a;
    }
    if (net->kind == 1 && net->members == 1) {
        for (j = 0; j < h2; j++) w->r[j] = elu(w->z[j]);
        for (i = 0; i < 3; i++) {
            double a = net->b3[i];
            for (j = 0; j < h2; j++) a += net->w3[i * h2 + j] * w->r[j];
            w->out[i] = tanh(a);
            cost += (w->out[i] - target[i]) * (w->out[i] - target[i]);
        }
        cost /= 3.0;
    } else if (net->kind == 1) {
        const int64_t members = net->members;
        for (j = 0; j < h2; j++) w->r[j] = elu(w->z[j]);
        const int64_t width = h2 / members;
        for (i = 0; i < 3 * members; i++) {
            double a = net->b3[i];
            for (j = (i / 3) * width; j < (i / 3 + 1) * width; j++) a += net->w3[i * h2 + j] * w->r[j];
            w->out[i] = tanh(a);
        }
        for (i = 0; i < 3; i++) {
            double m = 0.0;
            for (k = 0; k < members; k++) {
                const double d = w->out[3 * k + i] - target[i];
                m += w->out[3 * k + i];
                if (net->combine == 1) cost += d * d;
            }
            m /= (double)members;
            if (net->combine == 0) cost += (m - target[i]) * (m - target[i]);
        }
        cost /= net->combine == 0 ? 3.0 : 3.0 * (double)members;
    } else {
        for (j = 0; j < h2; j++) cost += w->z[j] * w->z[j];
        cost /= (double)h2;
    }
    return cost;
}

/* After style_forward: adds alpha * d(cost)/d(state) to cot[1..n] and returns alpha * d(cost)/d(dt). */
static double style_backward(const problem_t *P, const work_t *w, int64_t n, const double *target,
                             double alpha, double *cot)
{
    const net_t *net = &P->net;
    const double *params = P->params;
    const double *low = params + 9, *high = params + 15;
    const int64_t h1 = net->h1, h2 = net->h2;
    double d_q[3 * MAX_MEMBERS], d_z[MAX_HIDDEN], d_mean[MAX_HIDDEN], d_lse[MAX_HIDDEN], d_pre[MAX_HIDDEN];
    double grad_dt = 0.0;
    int64_t k, i, j;
    if (net->kind == 1 && net->members == 1) {
        for (i = 0; i < 3; i++)
            d_q[i] = alpha * 2.0 * (w->out[i] - target[i]) / 3.0 * (1.0 - w->out[i] * w->out[i]);
        for (j = 0; j < h2; j++) {
            double a = 0.0;
            for (i = 0; i < 3; i++) a += net->w3[i * h2 + j] * d_q[i];
            d_z[j] = a * (w->z[j] > 0 ? 1.0 : w->r[j] + 1.0);
        }
    } else if (net->kind == 1) {
        const int64_t members = net->members;
        for (i = 0; i < 3; i++) {
            double m = 0.0;
            for (k = 0; k < members; k++) m += w->out[3 * k + i];
            m /= (double)members;
            for (k = 0; k < members; k++) {
                const double o = w->out[3 * k + i];
                const double d = net->combine == 0 ? (m - target[i]) / (double)members : (o - target[i]) / (double)members;
                d_q[3 * k + i] = alpha * 2.0 * d / 3.0 * (1.0 - o * o);
            }
        }
        for (j = 0; j < h2; j++) {
            const int64_t member = j / (h2 / members);
            double a = 0.0;
            for (i = 3 * member; i < 3 * member + 3; i++) a += net->w3[i * h2 + j] * d_q[i];
            d_z[j] = a * (w->z[j] > 0 ? 1.0 : w->r[j] + 1.0);
        }
    } else {
        for (j = 0; j < h2; j++) d_z[j] = alpha * 2.0 * w->z[j] / (double)h2;
    }
    for (i = 0; i < h1; i++) {
        const int64_t first = (i / (h1 / net->members)) * (h2 / net->members), last = first + h2 / net->members;
        double a = 0.0, b = 0.0;
        for (j = first; j < last; j++) {
            a += net->w2[j * 2 * h1 + i] * d_z[j];
            b += net->w2[j * 2 * h1 + h1 + i] * d_z[j];
        }
        d_mean[i] = a / (double)n;
        d_lse[i] = b / w->total[i];
    }
    for (k = 0; k < n; k++) {
        double d_f[8] = {0, 0, 0, 0, 0, 0, 0, 0};
        double *c = cot + (k + 1) * 6;
        for (j = 0; j < h1; j++) {
            const double d_h = d_mean[j] + d_lse[j] * w->soft[k * h1 + j];
            d_pre[j] = w->pre1[k * h1 + j] > 0 ? d_h : d_h * (w->h[k * h1 + j] + 1.0);
        }
        for (j = 0; j < h1; j++) {
            const double *row = net->w1 + j * 8;
            for (i = 0; i < 8; i++) d_f[i] += row[i] * d_pre[j];
        }
        for (i = 0; i < 6; i++) c[i] += d_f[i] / (high[i] - low[i]);
        grad_dt += d_f[7];
    }
    return grad_dt;
}

/* Forward: applied controls, states, g and the objective (base + alpha * style) of one trajectory. */
static void evaluate(const problem_t *P, work_t *w, int64_t n, const double *initial, const double *var,
                     double dt, const double *scale, double dust, const double *target, double alpha,
                     double *g, double *objective, double *grad_final)
{
    const double decay = exp(-P->params[2] * dt);
    double base = 0.0;
    int64_t k;
    int i;
    memcpy(w->states, initial, 6 * sizeof(double));
    for (k = 0; k < n; k++) {
        const double *s = w->states + k * 6;
        double *next = w->states + (k + 1) * 6;
        for (i = 0; i < 3; i++) w->applied[k * 3 + i] = var[k * 3 + i] * scale[i];
        step(s, w->applied + k * 3, dt, decay, P->params, &w->tape[k]);
        for (i = 0; i < 3; i++) {
            next[i] = w->tape[k].p2[i];
            next[3 + i] = w->tape[k].vlive[i] ? w->tape[k].v3[i] : 0.0;
        }
        base += fabs(w->applied[k * 3]) + fabs(w->applied[k * 3 + 1]) + fabs(w->applied[k * 3 + 2]);
    }
    *g = success(P->config, w->states + n * 6, dust, grad_final);
    *objective = base / (3.0 * (double)n);
    if (P->net.kind != 0 && alpha != 0.0) *objective += alpha * style_forward(P, w, n, dt, dust, target);
}

/* The adjoint of the rollout for one trajectory: cotangent `cot` on states (n + 1, 6) -> d/d(applied)
 * added to grad_applied (n, 3) and d/d(dt) returned. */
static double adjoint(const problem_t *P, const work_t *w, int64_t n, double dt, const double *cot,
                      double *grad_applied)
{
    const double *params = P->params;
    const double k_spring = params[0], gravity = params[1], friction = params[2];
    const double *scale = params + 6;
    const double dec = exp(-friction * dt), friction_term = -friction * dec;
    double l[6], g_dt = 0.0;
    int64_t k;
    int i;
    memcpy(l, cot + n * 6, 6 * sizeof(double));
    for (k = n - 1; k >= 0; k--) {
        const double *s = w->states + k * 6;
        const step_t *st = &w->tape[k];
        double lam_p[3], half[3], lam_v3[3], lam_v1[3], prev[6], gd, capped;
        for (i = 0; i < 3; i++) {
            lam_p[i] = st->pkeep[i] ? l[i] : 0.0;
            half[i] = 0.5 * dt * lam_p[i];
            lam_v3[i] = (st->vlive[i] ? l[3 + i] : 0.0) + half[i];
        }
        gd = 0.5 * (lam_p[0] * (s[3] + st->v3[0]) + lam_p[1] * (s[4] + st->v3[1]) +
                    lam_p[2] * (s[5] + st->v3[2]));
        capped = st->cap ? lam_v3[2] : 0.0;
        gd += capped * 2.0 * s[2] / (dt * dt);
        lam_v3[2] = lam_v3[2] - capped;
        for (i = 0; i < 3; i++) lam_v1[i] = st->vkeep[i] ? lam_v3[i] : 0.0;
        prev[0] = lam_p[0];
        prev[1] = lam_p[1];
        prev[2] = lam_p[2] - 2.0 * capped / dt;
        prev[3] = lam_v1[0] * dec + half[0];
        prev[4] = lam_v1[1] + half[1];
        prev[5] = lam_v1[2] + half[2] - capped;
        if (st->spring_on) prev[1] -= lam_v1[1] * dt * k_spring;
        grad_applied[k * 3] += lam_v1[0] * dec * dt * scale[0];
        grad_applied[k * 3 + 1] += lam_v1[1] * dt * scale[1];
        grad_applied[k * 3 + 2] += st->air ? 0.0 : lam_v1[2] * dt * scale[2];
        gd += lam_v1[0] * (st->a[0] * dec + friction_term * (s[3] + st->a[0] * dt));
        gd += lam_v1[1] * (st->a[1] + st->spring);
        gd += lam_v1[2] * (st->air ? -gravity : st->a[2]);
        g_dt += gd;
        for (i = 0; i < 6; i++) l[i] = prev[i] + cot[k * 6 + i];
    }
    return g_dt;
}

/* Gradients after evaluate(): of the loss (objective + penalty relu(g + margin)) w.r.t. the scaled
 * variables and the dt logit, and of g w.r.t. the applied controls and dt (for the projection). */
static void gradients(const problem_t *P, work_t *w, int64_t n, const double *var, double logit, double dt,
                      const double *scale, const double *target, double alpha, double g,
                      const double *grad_final, double *grad_var, double *grad_logit, double *grad_g_dt)
{
    const double *config = P->config;
    const double penalty = (g + config[12] > 0.0) ? config[11] : 0.0;
    double grad_dt = 0.0, sig, dscale[3];
    int64_t k;
    int i;
    memset(w->cot, 0, sizeof(double) * (size_t)((n + 1) * 6));
    memset(w->grad_applied, 0, sizeof(double) * (size_t)(n * 3));
    memset(w->grad_g, 0, sizeof(double) * (size_t)(n * 3));
    /* g alone (final state only) */
    for (i = 0; i < 3; i++) w->cot[n * 6 + i] = grad_final[i];
    *grad_g_dt = adjoint(P, w, n, dt, w->cot, w->grad_g);
    /* the loss: penalty on the final state, style on every waypoint, base cost on the controls */
    for (i = 0; i < 3; i++) w->cot[n * 6 + i] = penalty * grad_final[i];
    if (P->net.kind != 0 && alpha != 0.0) grad_dt = style_backward(P, w, n, target, alpha, w->cot);
    grad_dt += adjoint(P, w, n, dt, w->cot, w->grad_applied);
    for (k = 0; k < n * 3; k++) w->grad_applied[k] += sgn(w->applied[k]) / (3.0 * (double)n);
    for (i = 0; i < 3; i++) dscale[i] = config[3 + i] == 0.0 ? 0.0 : -config[3 + i] * scale[i] / dt;
    for (k = 0; k < n; k++)
        for (i = 0; i < 3; i++) {
            grad_dt += w->grad_applied[k * 3 + i] * var[k * 3 + i] * dscale[i];
            grad_var[k * 3 + i] = w->grad_applied[k * 3 + i] * scale[i];
        }
    sig = 1.0 / (1.0 + exp(-logit));
    *grad_logit = grad_dt * dt * (config[2] - config[1]) * sig * (1.0 - sig);
}

/* One evaluation of a batch: objective, g, and the gradients (for tests against torch autograd).
 * variables (B, T, 3) are the scaled controls; grad_variables (B, T, 3), grad_logit (B),
 * grad_g_controls (B, T, 3) (w.r.t. the applied controls) and grad_g_dt (B) are written. */
int vb_objective(int64_t batch, int64_t steps, const int64_t *horizons, const double *initial,
                 const double *variables, const double *logit, const double *dust, const double *alpha,
                 const double *target, const double *params, const double *config, const int64_t *net_spec,
                 const double *weights, double *objective, double *g, double *grad_variables,
                 double *grad_logit, double *grad_g_controls, double *grad_g_dt)
{
    problem_t P;
    work_t w;
    int64_t b;
    P.params = params;
    P.config = config;
    P.steps = steps;
    if (net_from(net_spec, weights, &P.net) || !horizons_ok(batch, steps, horizons)) return -1;
    if (work_alloc(&w, steps, P.net.h1)) { work_free(&w); return -2; }
    memset(grad_variables, 0, sizeof(double) * (size_t)(batch * steps * 3));
    memset(grad_g_controls, 0, sizeof(double) * (size_t)(batch * steps * 3));
    for (b = 0; b < batch; b++) {
        const int64_t n = horizons[b];
        const double *var = variables + b * steps * 3;
        double scale[3], grad_final[3];
        const double dt = dt_of(config, logit[b]);
        scale_of(config, dt, scale);
        evaluate(&P, &w, n, initial + b * 6, var, dt, scale, dust[b], target + b * 3, alpha[b], &g[b],
                 &objective[b], grad_final);
        gradients(&P, &w, n, var, logit[b], dt, scale, target + b * 3, alpha[b], g[b], grad_final,
                  grad_variables + b * steps * 3, &grad_logit[b], &grad_g_dt[b]);
        memcpy(grad_g_controls + b * steps * 3, w.grad_g, sizeof(double) * (size_t)(n * 3));
    }
    work_free(&w);
    return 0;
}

typedef struct {
    double mean, square;
} moment_t;

/* One Adam step (betas 0.9 / 0.999, eps 1e-8) of one parameter, with the step's bias corrections
 * rate = lr / (1 - beta1^t) and root = sqrt(1 - beta2^t) (torch.optim.Adam's arithmetic). */
static double adam(double param, double grad, moment_t *m, double rate, double root)
{
    const double beta1 = 0.9, beta2 = 0.999, eps = 1e-8;
    m->mean = m->mean + (1.0 - beta1) * (grad - m->mean);
    m->square = m->square * beta2 + (1.0 - beta2) * grad * grad;
    return param - rate * (m->mean / (sqrt(m->square) / root + eps));
}

static void clamp_variables(double *var, int64_t n, const double *scale)
{
    int64_t k;
    int i;
    for (k = 0; k < n; k++)
        for (i = 0; i < 3; i++) {
            const double limit = 1.0 / scale[i];
            var[k * 3 + i] = dmax(dmin(var[k * 3 + i], limit), -limit);
        }
}

/* The projected-Adam loop of one stage for a batch (see the comment block above).
 * controls (B, T, 3): the applied controls to start from; logit (B): the dt logit to start from.
 * Writes best_controls (B, T, 3) (applied; padding zero), best_logit (B), best (B), best_g (B),
 * found (B), iterations (B) and converged (B). Returns 0, or < 0 on bad sizes / no memory. */
int vb_optimise(int64_t batch, int64_t steps, int64_t iterations, int64_t check_every,
                const int64_t *horizons, const double *initial, const double *controls, const double *logit,
                const double *dust, const double *alpha, const double *target, const double *params,
                const double *config, const int64_t *net_spec, const double *weights,
                double *best_controls, double *best_logit, double *best, double *best_g, uint8_t *found,
                int64_t *used, uint8_t *converged)
{
    problem_t P;
    work_t w;
    int64_t b, k, it;
    int i;
    double *var, *grad_var, *before, *new_controls;
    moment_t *moments;
    P.params = params;
    P.config = config;
    P.steps = steps;
    if (check_every <= 0 || iterations < 0) return -1;
    if (net_from(net_spec, weights, &P.net) || !horizons_ok(batch, steps, horizons)) return -1;
    var = malloc(sizeof(double) * (size_t)(steps * 3));
    grad_var = malloc(sizeof(double) * (size_t)(steps * 3));
    before = malloc(sizeof(double) * (size_t)(steps * 3));
    new_controls = malloc(sizeof(double) * (size_t)(steps * 3));
    moments = malloc(sizeof(moment_t) * (size_t)(steps * 3 + 1));
    if (work_alloc(&w, steps, P.net.h1) || !var || !grad_var || !before || !new_controls || !moments) {
        work_free(&w);
        free(var); free(grad_var); free(before); free(new_controls); free(moments);
        return -2;
    }
    memset(best_controls, 0, sizeof(double) * (size_t)(batch * steps * 3));
    for (b = 0; b < batch; b++) {
        const int64_t n = horizons[b];
        const double a = alpha[b], d = dust[b], *e = target + b * 3;
        const double margin = config[12], tolerance = config[13];
        const double *projection = config + 6;
        double ell = logit[b], dt = dt_of(config, ell), scale[3], grad_final[3];
        double g = 0.0, objective = 0.0, last_check = INFINITY, grad_ell = 0.0, grad_g_dt = 0.0;
        double *out = best_controls + b * steps * 3;
        int is_found = 0;
        int64_t count = 0;
        best[b] = INFINITY;
        best_g[b] = INFINITY;
        best_logit[b] = ell;
        converged[b] = 0;
        memcpy(out, controls + b * steps * 3, sizeof(double) * (size_t)(n * 3));
        scale_of(config, dt, scale);
        for (k = 0; k < n; k++)
            for (i = 0; i < 3; i++) var[k * 3 + i] = controls[(b * steps + k) * 3 + i] / scale[i];
        memset(moments, 0, sizeof(moment_t) * (size_t)(n * 3 + 1));
        for (it = 0; it <= iterations; it++) {
            double g_before, dt_before, predicted;
            int feasible, better;
            dt = dt_of(config, ell);
            scale_of(config, dt, scale);
            evaluate(&P, &w, n, initial + b * 6, var, dt, scale, d, e, a, &g, &objective, grad_final);
            feasible = g <= 0.0;
            better = (feasible && (!is_found || objective < best[b])) ||
                     (!is_found && !feasible && g < best_g[b]);
            if (better) {
                if (feasible) best[b] = objective;
                best_g[b] = g;
                is_found |= feasible;
                memcpy(out, w.applied, sizeof(double) * (size_t)(n * 3));
                best_logit[b] = ell;
            }
            if (it == iterations) break;
            if (it > 0 && it % check_every == 0) {
                const double threshold = last_check - tolerance * fabs(last_check) - 1e-12;
                const int improved = !isfinite(last_check) || best[b] < threshold;
                if (is_found && !improved) {
                    converged[b] = 1;
                    break;
                }
                last_check = best[b];
            }
            gradients(&P, &w, n, var, ell, dt, scale, e, a, g, grad_final, grad_var, &grad_ell,
                      &grad_g_dt);
            memcpy(before, w.applied, sizeof(double) * (size_t)(n * 3));
            g_before = g;
            dt_before = dt;
            {
                const double t = (double)(count + 1);
                const double bias1 = 1.0 - pow(0.9, t), root = sqrt(1.0 - pow(0.999, t));
                for (k = 0; k < n * 3; k++)
                    var[k] = adam(var[k], grad_var[k], &moments[k], config[9] / bias1, root);
                ell = adam(ell, grad_ell, &moments[n * 3], config[10] / bias1, root);
            }
            dt = dt_of(config, ell);
            scale_of(config, dt, scale);
            clamp_variables(var, n, scale);
            predicted = g_before;
            for (k = 0; k < n * 3; k++) {
                new_controls[k] = var[k] * scale[k % 3];
                predicted += w.grad_g[k] * (new_controls[k] - before[k]);
            }
            predicted += grad_g_dt * (dt - dt_before);
            if (predicted > -margin) {
                double curvature = 0.0, move;
                for (k = 0; k < n * 3; k++) curvature += w.grad_g[k] * w.grad_g[k] * projection[k % 3];
                curvature = dmax(curvature, 1e-12);
                move = (predicted + margin) / curvature;
                for (k = 0; k < n * 3; k++) {
                    new_controls[k] -= move * w.grad_g[k] * projection[k % 3];
                    var[k] = new_controls[k] / scale[k % 3];
                }
                clamp_variables(var, n, scale);
            }
            count++;
        }
        found[b] = (uint8_t)is_found;
        used[b] = count;
    }
    work_free(&w);
    free(var); free(grad_var); free(before); free(new_controls); free(moments);
    return 0;
}

/* Lets the file be built as a Python extension module by setuptools; it is loaded with ctypes. */
void *PyInit__rollout(void) { return 0; }
