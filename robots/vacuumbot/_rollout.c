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
#include <stdint.h>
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

/* Lets the file be built as a Python extension module by setuptools; it is loaded with ctypes. */
void *PyInit__rollout(void) { return 0; }
