/* Training of style networks (vadcli/model/native_train.py loads it with ctypes).
 *
 * K networks of one architecture ("members": SEP / SEP-ALL's one per evaluation emotion, an
 * ensemble's members, or one network alone) are trained by full-batch Adam, each on its own weighted
 * subset of one padded batch of trajectories, with a forward and a backward pass written by hand:
 * torch's per-operation overhead, not arithmetic, is what a network this small costs in torch.
 *
 * The network (vadcli/model/style_net.py): per waypoint h = elu(W1 x + b1) (H1 units); pooled
 * q = [masked mean_n h; masked logsumexp_n h] (2 H1); z = W2 q + b2 (H2). Kind 1 ("vad"):
 * out = tanh(W3 elu(z) + b3) (3), per-sample loss mean_d (out_d - y_d)^2. Kind 2 ("cost"): no head,
 * per-sample loss (mean_k z_k^2 - y)^2.
 *
 * One member's loss (vadcli/model/batched.py's fit_stacked, and fit_network for one network):
 *   sum_b w_b loss_b / sum_b w_b  +  l1 * sum |W1, W2, W3|  +  pull * sum_trainable (theta - anchor)^2
 * with the L1 subgradient sign(0) = 0 (torch's), and Adam (betas 0.9 / 0.999, eps 1e-8) exactly as
 * torch.optim.Adam computes it, on the trainable blocks only (the others keep their values: the
 * frozen trunk of `--adapt head`).
 *
 * Parameters of one member: one flat vector, blocks in the order W1 (H1, F), b1 (H1), W2 (H2, 2 H1),
 * b2 (H2), and for kind "vad" W3 (3, H2), b3 (3): the HDF5 datasets' order in records.
 * spec: [kind (1 vad, 2 cost), F, H1, H2]. Batch: x (B, T, F), mask (B, T) (a waypoint takes part in
 * both poolings where its mask byte is 1; every row a member uses needs one); sample weights (K, B)
 * (0: member k does not see trajectory b; a bootstrap sample's multiplicity otherwise); targets
 * (K, B, 3) for kind "vad", (K, B) for kind "cost". trainable: 6 bytes, one per block.
 *
 * Each member runs alone (its loss and Adam's steps are its own), so members may be trained together
 * or one at a time with the same results, bit for bit. Functions return 0, -1 on bad sizes or a row
 * without waypoints, -2 when out of memory.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define BLOCKS 6
#define MAX_HIDDEN 64
#define MAX_FEATURES 64

typedef struct {
    int64_t kind, features, h1, h2, outputs, size;
    int64_t offset[BLOCKS + 1]; /* start of each block in the flat vector; offset[BLOCKS] = size */
} layout_t;

typedef struct {
    int64_t batch, steps;
    const double *x;
    const uint8_t *mask;
    const double *weights; /* (K, B) */
    const double *targets; /* (K, B, outputs) */
} data_t;

typedef struct {
    double *d, *e;   /* (T, H1): one trajectory's elu'(pre) and exp(h) (exp(h - max) when h is large) */
    double *wt, *gt; /* (F, H1): W1 transposed, and its gradient */
    double *cache;   /* (B, H2): z of every trajectory, while the trunk is frozen */
} work_t;

#if defined(__GNUC__)
#define HOT static inline __attribute__((always_inline))
#else
#define HOT static inline
#endif

static double sgn(double x) { return x > 0 ? 1.0 : (x < 0 ? -1.0 : 0.0); }

static int layout_of(const int64_t *spec, layout_t *L)
{
    int64_t sizes[BLOCKS];
    int i;
    L->kind = spec[0];
    L->features = spec[1];
    L->h1 = spec[2];
    L->h2 = spec[3];
    if ((L->kind != 1 && L->kind != 2) || L->features < 1 || L->features > MAX_FEATURES || L->h1 < 1 ||
        L->h1 > MAX_HIDDEN || L->h2 < 1 || L->h2 > MAX_HIDDEN)
        return -1;
    L->outputs = L->kind == 1 ? 3 : 1;
    sizes[0] = L->h1 * L->features;
    sizes[1] = L->h1;
    sizes[2] = L->h2 * 2 * L->h1;
    sizes[3] = L->h2;
    sizes[4] = L->kind == 1 ? 3 * L->h2 : 0;
    sizes[5] = L->kind == 1 ? 3 : 0;
    L->offset[0] = 0;
    for (i = 0; i < BLOCKS; i++) L->offset[i + 1] = L->offset[i] + sizes[i];
    L->size = L->offset[BLOCKS];
    return 0;
}

static int data_ok(const data_t *D, int64_t members)
{
    int64_t m, b, n;
    if (D->batch < 1 || D->steps < 1) return 0;
    for (m = 0; m < members; m++) {
        double count = 0.0;
        for (b = 0; b < D->batch; b++) {
            const double w = D->weights[m * D->batch + b];
            int any = 0;
            if (!(w >= 0.0)) return 0;
            if (w == 0.0) continue;
            count += w;
            for (n = 0; n < D->steps; n++) any |= D->mask[b * D->steps + n] != 0;
            if (!any) return 0;
        }
        if (!(count > 0.0)) return 0;
    }
    return 1;
}

static int work_alloc(work_t *w, const layout_t *L, const data_t *D)
{
    w->d = malloc(sizeof(double) * (size_t)(D->steps * L->h1));
    w->e = malloc(sizeof(double) * (size_t)(D->steps * L->h1));
    w->wt = malloc(sizeof(double) * (size_t)(L->features * L->h1));
    w->gt = malloc(sizeof(double) * (size_t)(L->features * L->h1));
    w->cache = malloc(sizeof(double) * (size_t)(D->batch * L->h2));
    return (w->d && w->e && w->wt && w->gt && w->cache) ? 0 : -2;
}

static void work_free(work_t *w)
{
    free(w->d);
    free(w->e);
    free(w->wt);
    free(w->gt);
    free(w->cache);
}

static int trunk_frozen(const uint8_t *trainable) { return !trainable[0] && !trainable[1] && !trainable[2] && !trainable[3]; }

/* exp(x) to within an ulp or so, 0 below -708 (x must not exceed 709), written without branches so
 * that the loops over units that call it compile to vector code: x = k ln 2 + r, |r| <= ln 2 / 2,
 * exp(r) by its Taylor polynomial of degree 13 (truncation below 2e-16), times 2^k built in the bits. */
HOT double exp_vector(double x)
{
    const double magic = 6755399441055744.0; /* 1.5 * 2^52: adding it rounds to an integer */
    const double log2e = 1.4426950408889634, ln2_hi = 6.93147180369123816490e-01,
                 ln2_lo = 1.90821492927058770002e-10;
    const int low = x < -708.0;
    const double xc = low ? -708.0 : x;
    double y, k, r, p, scale, result;
    int64_t bits, base;
    y = xc * log2e + magic;
    k = y - magic;
    r = (xc - k * ln2_hi) - k * ln2_lo;
    { /* Estrin's scheme: a short dependency chain */
        const double r2 = r * r, r4 = r2 * r2, r8 = r4 * r4;
        const double a0 = 1.0 + r, a1 = 0.5 + r * (1.0 / 6.0), a2 = 1.0 / 24.0 + r * (1.0 / 120.0);
        const double a3 = 1.0 / 720.0 + r * (1.0 / 5040.0), a4 = 1.0 / 40320.0 + r * (1.0 / 362880.0);
        const double a5 = 1.0 / 3628800.0 + r * (1.0 / 39916800.0);
        const double a6 = 1.0 / 479001600.0 + r * (1.0 / 6227020800.0);
        p = ((a0 + a1 * r2) + (a2 + a3 * r2) * r4) + ((a4 + a5 * r2) + a6 * r4) * r8;
    }
    memcpy(&bits, &y, sizeof bits);
    memcpy(&base, &magic, sizeof base);
    bits = (bits - base + 1023) * ((int64_t)1 << 52);
    memcpy(&scale, &bits, sizeof scale);
    result = p * scale;
    return low ? 0.0 : result;
}

/* The per-waypoint layer and both poolings of one trajectory, for H1 units and F features (the
 * callers pass constants for the default sizes, so that the loops over units compile to vector code):
 * q (2 H1) = [mean h; logsumexp h], s (H1) the sums of w->e; w->d = elu'(pre), w->e = exp(h) per
 * waypoint (exp(h - max h) for a unit whose largest h passes 700). Returns the number of waypoints. */
HOT int64_t pool(const double *restrict x, const uint8_t *restrict mask, int64_t T, const double *restrict wt,
                 const double *restrict b1, double *restrict d, double *restrict e, double *restrict q,
                 double *restrict s, const int64_t H1, const int64_t F)
{
    double total[MAX_HIDDEN], top[MAX_HIDDEN], pre[MAX_HIDDEN], h[MAX_HIDDEN];
    int64_t n, j, f, count = 0;
    int large = 0;
    for (j = 0; j < H1; j++) {
        total[j] = 0.0;
        top[j] = -INFINITY;
        s[j] = 0.0;
    }
    for (n = 0; n < T; n++) {
        const double *xn = x + n * F;
        double *dn = d + n * H1, *en = e + n * H1;
        if (!mask[n]) continue;
        for (j = 0; j < H1; j++) pre[j] = b1[j];
        for (f = 0; f < F; f++) {
            const double xf = xn[f];
            for (j = 0; j < H1; j++) pre[j] += wt[f * H1 + j] * xf;
        }
        for (j = 0; j < H1; j++) {
            const int positive = pre[j] > 0.0;
            const double grow = exp_vector(positive ? 0.0 : pre[j]); /* exp(pre) where pre <= 0 */
            const double value = positive ? pre[j] : grow - 1.0;
            const double capped = value < 700.0 ? value : 700.0;
            h[j] = value;
            dn[j] = positive ? 1.0 : grow;
            total[j] += value;
            top[j] = value > top[j] ? value : top[j];
            en[j] = exp_vector(capped);
        }
        for (j = 0; j < H1; j++) s[j] += en[j];
        count++;
    }
    for (j = 0; j < H1; j++) large |= top[j] >= 700.0;
    if (large) /* a stable logsumexp for the units with large activations: exp(h - max h) */
        for (j = 0; j < H1; j++) {
            if (top[j] < 700.0) continue;
            s[j] = 0.0;
            for (n = 0; n < T; n++) {
                double p = b1[j];
                if (!mask[n]) continue;
                for (f = 0; f < F; f++) p += wt[f * H1 + j] * x[n * F + f];
                e[n * H1 + j] = exp((p > 0.0 ? p : expm1(p)) - top[j]);
                s[j] += e[n * H1 + j];
            }
        }
    for (j = 0; j < H1; j++) {
        q[j] = total[j] / (double)count;
        q[H1 + j] = top[j] >= 700.0 ? top[j] + log(s[j]) : log(s[j]);
    }
    (void)h;
    return count;
}

/* The gradient of W1 (transposed, into gt) and b1 from one trajectory's gradient gq (2 H1) of q. */
HOT void unpool(const double *restrict x, const uint8_t *restrict mask, int64_t T, const double *restrict d,
                const double *restrict e, const double *restrict gq, const double *restrict s, int64_t count,
                double *restrict gt, double *restrict gb1, const int64_t H1, const int64_t F)
{
    double gmean[MAX_HIDDEN], glse[MAX_HIDDEN], gpre[MAX_HIDDEN];
    int64_t n, j, f;
    for (j = 0; j < H1; j++) {
        gmean[j] = gq[j] / (double)count;
        glse[j] = gq[H1 + j] / s[j];
    }
    for (n = 0; n < T; n++) {
        const double *xn = x + n * F, *dn = d + n * H1, *en = e + n * H1;
        if (!mask[n]) continue;
        for (j = 0; j < H1; j++) gpre[j] = (gmean[j] + glse[j] * en[j]) * dn[j];
        for (f = 0; f < F; f++) {
            const double xf = xn[f];
            for (j = 0; j < H1; j++) gt[f * H1 + j] += gpre[j] * xf;
        }
        for (j = 0; j < H1; j++) gb1[j] += gpre[j];
    }
}

static int64_t pool_any(const layout_t *L, const data_t *D, int64_t b, const double *b1, work_t *w, double *q,
                        double *s)
{
    const int64_t T = D->steps, F = L->features;
    const double *x = D->x + b * T * F;
    const uint8_t *mask = D->mask + b * T;
    if (L->h1 == 8 && F == 8) return pool(x, mask, T, w->wt, b1, w->d, w->e, q, s, 8, 8);
    return pool(x, mask, T, w->wt, b1, w->d, w->e, q, s, L->h1, F);
}

static void unpool_any(const layout_t *L, const data_t *D, int64_t b, work_t *w, const double *gq,
                       const double *s, int64_t count, double *gb1)
{
    const int64_t T = D->steps, F = L->features;
    const double *x = D->x + b * T * F;
    const uint8_t *mask = D->mask + b * T;
    if (L->h1 == 8 && F == 8)
        unpool(x, mask, T, w->d, w->e, gq, s, count, w->gt, gb1, 8, 8);
    else
        unpool(x, mask, T, w->d, w->e, gq, s, count, w->gt, gb1, L->h1, F);
}

static void transpose_in(const layout_t *L, const double *p, work_t *w)
{
    int64_t j, f;
    for (j = 0; j < L->h1; j++)
        for (f = 0; f < L->features; f++) w->wt[f * L->h1 + j] = p[L->offset[0] + j * L->features + f];
}

/* The trunk of one trajectory: z (H2) = W2 q + b2, with q, s as pool's; returns the waypoints. */
static int64_t trunk(const layout_t *L, const data_t *D, int64_t b, const double *p, work_t *w, double *q,
                     double *s, double *z)
{
    const int64_t H1 = L->h1, H2 = L->h2;
    const double *W2 = p + L->offset[2], *b2 = p + L->offset[3];
    const int64_t count = pool_any(L, D, b, p + L->offset[1], w, q, s);
    int64_t j, k;
    for (k = 0; k < H2; k++) {
        const double *row = W2 + k * 2 * H1;
        double acc = 0.0;
        for (j = 0; j < 2 * H1; j++) acc += row[j] * q[j];
        z[k] = acc + b2[k];
    }
    return count;
}

/* One member's loss and data loss at parameters p, and (where grad is not NULL) their gradient on the
 * trainable blocks (the frozen blocks' entries are zero). With the trunk frozen, z comes from
 * w->cache, which fill_cache wrote for these parameters. */
static void evaluate(const layout_t *L, const data_t *D, int64_t m, const double *p, const double *anchor,
                     double pull, double l1, const uint8_t *trainable, int use_cache, work_t *w, double *grad,
                     double *loss, double *data)
{
    const int64_t F = L->features, H1 = L->h1, H2 = L->h2, O = L->outputs;
    const double *W2 = p + L->offset[2], *W3 = p + L->offset[4], *b3 = p + L->offset[5];
    const double *wm = D->weights + m * D->batch, *ym = D->targets + m * D->batch * O;
    const int waypoint_grad = grad && (trainable[0] || trainable[1]);
    const int trunk_grad = grad && (trainable[0] || trainable[1] || trainable[2] || trainable[3]);
    double count = 0.0, sum = 0.0, absolute = 0.0, anchored = 0.0;
    int64_t b, i, j, k, f, d;
    if (grad) memset(grad, 0, sizeof(double) * (size_t)L->size);
    if (!use_cache) transpose_in(L, p, w);
    if (waypoint_grad) memset(w->gt, 0, sizeof(double) * (size_t)(F * H1));
    for (b = 0; b < D->batch; b++) count += wm[b];
    for (b = 0; b < D->batch; b++) {
        const double wb = wm[b], *yb = ym + b * O, scale = wb / count;
        double q[2 * MAX_HIDDEN], s[MAX_HIDDEN], z[MAX_HIDDEN], gz[MAX_HIDDEN];
        int64_t waypoints = 0;
        if (wb == 0.0) continue;
        if (use_cache)
            memcpy(z, w->cache + b * H2, sizeof(double) * (size_t)H2);
        else
            waypoints = trunk(L, D, b, p, w, q, s, z);
        if (L->kind == 1) {
            double r[MAX_HIDDEN], out[3], per = 0.0;
            for (k = 0; k < H2; k++) r[k] = z[k] > 0.0 ? z[k] : expm1(z[k]);
            for (d = 0; d < 3; d++) {
                double acc = 0.0;
                for (k = 0; k < H2; k++) acc += W3[d * H2 + k] * r[k];
                out[d] = tanh(acc + b3[d]);
                per += (out[d] - yb[d]) * (out[d] - yb[d]);
            }
            sum += wb * (per / 3.0);
            if (!grad) continue;
            for (k = 0; k < H2; k++) gz[k] = 0.0;
            for (d = 0; d < 3; d++) {
                const double ga = scale * 2.0 * (out[d] - yb[d]) / 3.0 * (1.0 - out[d] * out[d]);
                if (trainable[4])
                    for (k = 0; k < H2; k++) grad[L->offset[4] + d * H2 + k] += ga * r[k];
                if (trainable[5]) grad[L->offset[5] + d] += ga;
                for (k = 0; k < H2; k++) gz[k] += W3[d * H2 + k] * ga;
            }
            for (k = 0; k < H2; k++) gz[k] *= z[k] > 0.0 ? 1.0 : exp(z[k]);
        } else {
            double c = 0.0;
            for (k = 0; k < H2; k++) c += z[k] * z[k];
            c /= (double)H2;
            sum += wb * ((c - yb[0]) * (c - yb[0]));
            if (!grad) continue;
            for (k = 0; k < H2; k++) gz[k] = scale * 2.0 * (c - yb[0]) * 2.0 * z[k] / (double)H2;
        }
        if (!trunk_grad) continue;
        {
            double gq[2 * MAX_HIDDEN];
            for (i = 0; i < 2 * H1; i++) gq[i] = 0.0;
            for (k = 0; k < H2; k++) {
                const double *row = W2 + k * 2 * H1;
                double *g = grad + L->offset[2] + k * 2 * H1;
                if (trainable[2])
                    for (i = 0; i < 2 * H1; i++) g[i] += gz[k] * q[i];
                if (trainable[3]) grad[L->offset[3] + k] += gz[k];
                for (i = 0; i < 2 * H1; i++) gq[i] += row[i] * gz[k];
            }
            if (waypoint_grad) unpool_any(L, D, b, w, gq, s, waypoints, grad + L->offset[1]);
        }
    }
    if (waypoint_grad) {
        if (trainable[0])
            for (j = 0; j < H1; j++)
                for (f = 0; f < F; f++) grad[L->offset[0] + j * F + f] = w->gt[f * H1 + j];
        if (!trainable[1]) memset(grad + L->offset[1], 0, sizeof(double) * (size_t)H1);
    }
    for (i = 0; i < BLOCKS; i += 2) /* the weight matrices: blocks 0, 2, 4 */
        for (k = L->offset[i]; k < L->offset[i + 1]; k++) {
            absolute += fabs(p[k]);
            if (grad && trainable[i]) grad[k] += l1 * sgn(p[k]);
        }
    if (anchor && pull > 0.0)
        for (i = 0; i < BLOCKS; i++) {
            if (!trainable[i]) continue;
            for (k = L->offset[i]; k < L->offset[i + 1]; k++) {
                const double delta = p[k] - anchor[k];
                anchored += delta * delta;
                if (grad) grad[k] += pull * 2.0 * delta;
            }
        }
    *data = sum / count;
    *loss = *data + l1 * absolute;
    if (anchor && pull > 0.0) *loss += pull * anchored;
}

static void fill_cache(const layout_t *L, const data_t *D, int64_t m, const double *p, work_t *w)
{
    double q[2 * MAX_HIDDEN], s[MAX_HIDDEN];
    int64_t b;
    transpose_in(L, p, w);
    for (b = 0; b < D->batch; b++)
        if (D->weights[m * D->batch + b] != 0.0) trunk(L, D, b, p, w, q, s, w->cache + b * L->h2);
}

/* Each member's loss (K), data loss (K) and gradient (K, P) at params (K, P); anchor (K, P) or NULL. */
int vt_loss(int64_t members, const int64_t *spec, int64_t batch, int64_t steps, const double *x,
            const uint8_t *mask, const double *weights, const double *targets, const double *params,
            const double *anchor, double pull, double l1, const uint8_t *trainable, double *loss, double *data,
            double *grad)
{
    layout_t L;
    data_t D = {batch, steps, x, mask, weights, targets};
    work_t w;
    int64_t m;
    if (members < 1 || layout_of(spec, &L) || !data_ok(&D, members)) return -1;
    if (work_alloc(&w, &L, &D)) {
        work_free(&w);
        return -2;
    }
    for (m = 0; m < members; m++)
        evaluate(&L, &D, m, params + m * L.size, anchor ? anchor + m * L.size : NULL, pull, l1, trainable, 0,
                 &w, grad + m * L.size, &loss[m], &data[m]);
    work_free(&w);
    return 0;
}

/* Adam on every member still active, from its iteration count up to `until` (at most `cap`).
 * In and out, per member: params, first and second moments (K, P), iterations (K), last_check (K,
 * the loss at the last convergence check, INFINITY before the first), active (K). Out: loss (K),
 * data (K) of the last iteration run. A member stops when, at an iteration that is a multiple of
 * check_every, its loss exceeds last_check * (1 - tolerance) (the step of that iteration is taken),
 * or at the cap. Returns as vt_loss. */
int vt_fit(int64_t members, const int64_t *spec, int64_t batch, int64_t steps, const double *x,
           const uint8_t *mask, const double *weights, const double *targets, const double *anchor, double pull,
           double l1, const uint8_t *trainable, double learning_rate, int64_t cap, int64_t check_every,
           double tolerance, int64_t until, double *params, double *first, double *second, int64_t *iterations,
           double *last_check, uint8_t *active, double *loss, double *data)
{
    const double beta1 = 0.9, beta2 = 0.999, eps = 1e-8;
    layout_t L;
    data_t D = {batch, steps, x, mask, weights, targets};
    work_t w;
    double *grad;
    int64_t m, k;
    int i;
    if (members < 1 || check_every < 1 || cap < 1 || until > cap || layout_of(spec, &L) || !data_ok(&D, members))
        return -1;
    grad = malloc(sizeof(double) * (size_t)L.size);
    if (work_alloc(&w, &L, &D) || !grad) {
        work_free(&w);
        free(grad);
        return -2;
    }
    for (m = 0; m < members; m++) {
        double *p = params + m * L.size, *mean = first + m * L.size, *square = second + m * L.size;
        const double *a = anchor ? anchor + m * L.size : NULL;
        const int cached = trunk_frozen(trainable);
        if (!active[m]) continue;
        if (cached) fill_cache(&L, &D, m, p, &w);
        while (iterations[m] < until) {
            const int64_t it = iterations[m] + 1;
            const double t = (double)it;
            const double rate = learning_rate / (1.0 - pow(beta1, t)), root = sqrt(1.0 - pow(beta2, t));
            evaluate(&L, &D, m, p, a, pull, l1, trainable, cached, &w, grad, &loss[m], &data[m]);
            for (i = 0; i < BLOCKS; i++) {
                if (!trainable[i]) continue;
                for (k = L.offset[i]; k < L.offset[i + 1]; k++) {
                    mean[k] = mean[k] + (1.0 - beta1) * (grad[k] - mean[k]);
                    square[k] = square[k] * beta2 + (1.0 - beta2) * grad[k] * grad[k];
                    p[k] = p[k] - rate * (mean[k] / (sqrt(square[k]) / root + eps));
                }
            }
            iterations[m] = it;
            if (it % check_every == 0) {
                if (loss[m] > last_check[m] * (1.0 - tolerance)) {
                    active[m] = 0;
                    break;
                }
                last_check[m] = loss[m];
            }
        }
        if (iterations[m] >= cap) active[m] = 0;
    }
    work_free(&w);
    free(grad);
    return 0;
}

/* Lets the file be built as a Python extension module by setuptools; it is loaded with ctypes. */
void *PyInit__train(void) { return 0; }
