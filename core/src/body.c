/* The body-model estimator (loomcap/body.h). docs/calibration.md, "Body model". */
#include "loomcap/body.h"

#include <math.h>
#include <string.h>

#include "loomcap/quaternion.h"

#define LC_BODY_PI 3.14159265358979323846

lc_body_params lc_body_default_params(void)
{
    lc_body_params p;
    p.axis_time_constant_s = 10.0;
    p.min_excursion_rad = 0.35;
    p.max_planarity = 0.5;
    p.max_correction_rad = 25.0 * LC_BODY_PI / 180.0;
    p.carrying_angle_rad = 0.0;
    p.max_disturbance = 0.2;
    p.heading_time_constant_s = 2.0;
    p.hyperextension_rad = 0.0;
    p.settle_time_s = 1.0;
    p.still_rate_rad_s = 0.1;
    p.parent_axis = 0;
    p.heading = 1;
    p.joint_range = 1;
    return p;
}

static int lc_body_positive(double v)
{
    return isfinite(v) && v > 0.0;
}

static int lc_body_switch(int v)
{
    return v == 0 || v == 1;
}

lc_status lc_body_check_params(const lc_body_params *p)
{
    if (!p) return LC_ERR_ARGUMENT;
    if (!lc_body_positive(p->axis_time_constant_s) || !lc_body_positive(p->min_excursion_rad)
        || !lc_body_positive(p->max_planarity) || !lc_body_positive(p->max_correction_rad)
        || !lc_body_positive(p->max_disturbance) || !lc_body_positive(p->heading_time_constant_s)
        || !lc_body_positive(p->settle_time_s) || !lc_body_positive(p->still_rate_rad_s))
        return LC_ERR_CONFIG;
    if (!(fabs(p->carrying_angle_rad) < 0.5 * LC_BODY_PI)) return LC_ERR_CONFIG;
    if (!(p->hyperextension_rad >= 0.0 && p->hyperextension_rad < 0.5 * LC_BODY_PI)) return LC_ERR_CONFIG;
    if (!lc_body_switch(p->parent_axis) || !lc_body_switch(p->heading) || !lc_body_switch(p->joint_range))
        return LC_ERR_CONFIG;
    return LC_OK;
}

lc_status lc_body_init(lc_body_state *state, uint32_t nodes, const double *nominal_wxyz, uint32_t hinges,
                       const uint32_t *hinge_nodes, const double *flexion_sign, double step_s)
{
    if (!state || !nominal_wxyz || (hinges > 0 && (!hinge_nodes || !flexion_sign))) return LC_ERR_ARGUMENT;
    if (nodes == 0 || nodes > LC_BODY_MAX_NODES || hinges > LC_BODY_MAX_HINGES) return LC_ERR_ARGUMENT;
    if (!lc_body_positive(step_s)) return LC_ERR_ARGUMENT;
    int used[LC_BODY_MAX_NODES] = {0};
    for (uint32_t h = 0; h < 2 * hinges; ++h) {
        if (hinge_nodes[h] >= nodes || used[hinge_nodes[h]]) return LC_ERR_ARGUMENT;
        used[hinge_nodes[h]] = 1;
    }
    for (uint32_t h = 0; h < hinges; ++h)
        if (flexion_sign[h] != 1.0 && flexion_sign[h] != -1.0) return LC_ERR_ARGUMENT;
    for (uint32_t i = 0; i < nodes; ++i) {
        const double *q = nominal_wxyz + 4 * i;
        double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
        if (!isfinite(n) || !(n > 0.0)) return LC_ERR_ARGUMENT;
    }
    memset(state, 0, sizeof *state);
    state->nodes = nodes;
    state->hinges = hinges;
    state->step_s = step_s;
    for (uint32_t i = 0; i < nodes; ++i) {
        const double *q = nominal_wxyz + 4 * i;
        double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
        for (int c = 0; c < 4; ++c) state->nominal[i][c] = q[c] / n;
    }
    for (uint32_t h = 0; h < hinges; ++h) {
        state->hinge[h].parent = hinge_nodes[2 * h];
        state->hinge[h].child = hinge_nodes[2 * h + 1];
        state->hinge[h].flexion_sign = flexion_sign[h];
        state->hinge[h].heading_lowpass[0] = 1.0;
        state->hinge[h].untrusted_seen = 1; /* the filters start with the first sample */
        state->hinge[h].still = 1;
    }
    return LC_OK;
}

static lc_quat lc_body_quat(const double *q)
{
    lc_quat r = {q[0], q[1], q[2], q[3]};
    return r;
}

static lc_vec3 lc_body_vec(const double *v)
{
    lc_vec3 r = {v[0], v[1], v[2]};
    return r;
}

static double lc_body_dot(lc_vec3 a, lc_vec3 b)
{
    return a.x * b.x + a.y * b.y + a.z * b.z;
}

static lc_vec3 lc_body_cross(lc_vec3 a, lc_vec3 b)
{
    lc_vec3 r = {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
    return r;
}

static lc_quat lc_body_axis_angle(lc_vec3 axis, double angle)
{
    double s = sin(0.5 * angle);
    lc_quat q = {cos(0.5 * angle), s * axis.x, s * axis.y, s * axis.z};
    return q;
}

/* The smallest rotation taking unit vector a onto b. */
static lc_quat lc_body_between(lc_vec3 a, lc_vec3 b)
{
    lc_vec3 c = lc_body_cross(a, b);
    lc_quat q = {1.0 + lc_body_dot(a, b), c.x, c.y, c.z};
    double n = lc_quat_norm(q);
    lc_quat r = {q.w / n, q.x / n, q.y / n, q.z / n};
    return r;
}

/* q^fraction: the rotation's angle times fraction, its axis kept. */
static lc_quat lc_body_scale(lc_quat q, double fraction)
{
    if (q.w < 0.0) q = (lc_quat){-q.w, -q.x, -q.y, -q.z};
    double w = q.w > 1.0 ? 1.0 : (q.w < -1.0 ? -1.0 : q.w);
    double angle = 2.0 * acos(w);
    double norm = sqrt(q.x * q.x + q.y * q.y + q.z * q.z);
    lc_vec3 axis = {1.0, 0.0, 0.0};
    if (norm > 1e-12) axis = (lc_vec3){q.x / norm, q.y / norm, q.z / norm};
    return lc_body_axis_angle(axis, angle * fraction);
}

/* Eigen-decomposition of a symmetric 3x3 (row-major) by cyclic Jacobi: the
 * eigenvector of the largest eigenvalue, the largest and the middle value. */
static void lc_body_principal(const double m[9], lc_vec3 *axis, double *largest, double *middle)
{
    double a[3][3], v[3][3] = {{1.0, 0.0, 0.0}, {0.0, 1.0, 0.0}, {0.0, 0.0, 1.0}};
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) a[i][j] = 0.5 * (m[3 * i + j] + m[3 * j + i]);
    for (int sweep = 0; sweep < 60; ++sweep) {
        double off = fabs(a[0][1]) + fabs(a[0][2]) + fabs(a[1][2]);
        double scale = fabs(a[0][0]) + fabs(a[1][1]) + fabs(a[2][2]);
        if (off == 0.0 || off <= 1e-17 * scale) break;
        for (int p = 0; p < 2; ++p) {
            for (int q = p + 1; q < 3; ++q) {
                if (a[p][q] == 0.0) continue;
                double theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                double t = (theta >= 0.0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1.0));
                double c = 1.0 / sqrt(t * t + 1.0), s = t * c;
                for (int k = 0; k < 3; ++k) { /* a <- a J (columns p, q) */
                    double akp = a[k][p], akq = a[k][q];
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for (int k = 0; k < 3; ++k) { /* a <- J^T a (rows p, q) */
                    double apk = a[p][k], aqk = a[q][k];
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for (int k = 0; k < 3; ++k) {
                    double vkp = v[k][p], vkq = v[k][q];
                    v[k][p] = c * vkp - s * vkq;
                    v[k][q] = s * vkp + c * vkq;
                }
            }
        }
    }
    int order[3] = {0, 1, 2};
    for (int i = 0; i < 2; ++i)
        for (int j = 0; j < 2 - i; ++j)
            if (a[order[j]][order[j]] > a[order[j + 1]][order[j + 1]]) {
                int t = order[j];
                order[j] = order[j + 1];
                order[j + 1] = t;
            }
    int top = order[2];
    *axis = (lc_vec3){v[0][top], v[1][top], v[2][top]};
    *largest = a[top][top];
    *middle = a[order[1]][order[1]];
}

/* How far an axis from a moment is trusted (0..1), before the hold. */
static double lc_body_trust(const lc_body_params *p, double largest, double middle, int clean)
{
    double top = largest > 1e-300 ? largest : 1e-300;
    double planarity = sqrt((middle > 0.0 ? middle : 0.0) / top);
    double excursion = sqrt((largest > 0.0 ? largest : 0.0) * p->axis_time_constant_s);
    double trust = excursion / p->min_excursion_rad - 1.0;
    trust = trust < 0.0 ? 0.0 : (trust > 1.0 ? 1.0 : trust);
    if (!(planarity < p->max_planarity) || !clean) trust = 0.0;
    return trust;
}

static const lc_vec3 lc_body_y = {0.0, 1.0, 0.0};
static const lc_vec3 lc_body_z = {0.0, 0.0, 1.0};

/* One hinge side: the moment updated with rate w, its axis (sign toward
 * reference) and trust after the hold. */
static void lc_body_side(const lc_body_params *p, double step, lc_body_hinge_state *h, int side, lc_vec3 w,
                         lc_vec3 reference, int clean, lc_vec3 *axis, double *trust)
{
    double lam = exp(-step / p->axis_time_constant_s);
    double wv[3] = {w.x, w.y, w.z};
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) h->moment[side][3 * i + j] = wv[i] * wv[j] * step + lam * h->moment[side][3 * i + j];
    double largest, middle;
    lc_body_principal(h->moment[side], axis, &largest, &middle);
    if (lc_body_dot(*axis, reference) < 0.0) *axis = (lc_vec3){-axis->x, -axis->y, -axis->z};
    *trust = lc_body_trust(p, largest, middle, clean);
    if (*trust >= 1.0) {
        h->held[side] = 1;
        h->held_axis[side][0] = axis->x;
        h->held_axis[side][1] = axis->y;
        h->held_axis[side][2] = axis->z;
    }
    if (h->held[side]) {
        *axis = lc_body_vec(h->held_axis[side]);
        *trust = 1.0;
    }
}

static void lc_body_put(double *dst, lc_quat q)
{
    dst[0] = q.w;
    dst[1] = q.x;
    dst[2] = q.y;
    dst[3] = q.z;
}

lc_status lc_body_update(const lc_body_params *params, lc_body_state *state, const double *orientation_wxyz,
                         const double *gyroscope_rad_s, const double *disturbance, const uint8_t *saturated,
                         double *segment_wxyz, double *mounting_wxyz, double *heading_rad, double *confidence)
{
    if (!params || !state || !orientation_wxyz || !gyroscope_rad_s || !segment_wxyz) return LC_ERR_ARGUMENT;
    if (state->nodes == 0 || state->nodes > LC_BODY_MAX_NODES || state->hinges > LC_BODY_MAX_HINGES)
        return LC_ERR_ARGUMENT;
    lc_status status = lc_body_check_params(params);
    if (status != LC_OK) return status;
    const lc_body_params *p = params;
    uint32_t n = state->nodes;
    double step = state->step_s;
    uint64_t k = state->samples;

    int known[LC_BODY_MAX_NODES];
    lc_quat q[LC_BODY_MAX_NODES];
    lc_vec3 w[LC_BODY_MAX_NODES];
    lc_quat correction[LC_BODY_MAX_NODES];
    double conf[LC_BODY_MAX_NODES], heading[LC_BODY_MAX_NODES], dist[LC_BODY_MAX_NODES];
    for (uint32_t i = 0; i < n; ++i) {
        const double *qi = orientation_wxyz + 4 * i, *wi = gyroscope_rad_s + 3 * i;
        known[i] = isfinite(qi[0]) && isfinite(qi[1]) && isfinite(qi[2]) && isfinite(qi[3]) && isfinite(wi[0])
                   && isfinite(wi[1]) && isfinite(wi[2]);
        q[i] = known[i] ? lc_body_quat(qi) : lc_quat_identity();
        w[i] = known[i] ? lc_body_vec(wi) : (lc_vec3){0.0, 0.0, 0.0};
        correction[i] = lc_quat_identity();
        conf[i] = 0.0;
        heading[i] = 0.0;
        dist[i] = disturbance ? disturbance[i] : 0.0;
    }
    int recovered_of[LC_BODY_MAX_HINGES] = {0}; /* this sample's settledness per hinge, for the range below */
    for (uint32_t j = 0; j < state->hinges; ++j) {
        lc_body_hinge_state *h = &state->hinge[j];
        uint32_t pa = h->parent, ch = h->child;
        int both = known[pa] && known[ch];
        lc_quat r_cp = lc_quat_multiply(lc_quat_conjugate(q[ch]), q[pa]); /* parent node frame -> child's */
        lc_vec3 rel_c = {0.0, 0.0, 0.0};
        if (both) {
            lc_vec3 wp = lc_quat_rotate(r_cp, w[pa]);
            rel_c = (lc_vec3){w[ch].x - wp.x, w[ch].y - wp.y, w[ch].z - wp.z};
        }
        lc_vec3 rel_p = lc_quat_rotate(lc_quat_conjugate(r_cp), rel_c);
        lc_vec3 nominal_p = lc_quat_rotate(lc_quat_conjugate(lc_body_quat(state->nominal[pa])), lc_body_y);
        lc_vec3 nominal_c_long = lc_quat_rotate(lc_quat_conjugate(lc_body_quat(state->nominal[ch])), lc_body_z);
        double worst = dist[pa] > dist[ch] ? dist[pa] : dist[ch];
        if (!(worst < p->max_disturbance)) {
            h->disturbed_seen = 1;
            h->last_disturbed = k;
        }
        double still_squared = p->still_rate_rad_s * p->still_rate_rad_s;
        int still_now = lc_body_dot(w[pa], w[pa]) <= still_squared && lc_body_dot(w[ch], w[ch]) <= still_squared;
        int clipped = saturated && (saturated[pa] || saturated[ch]);
        if (!both || clipped) { /* a filter starting (still counts then) or clipped (never still) */
            h->untrusted_seen = 1;
            h->last_untrusted = k;
            h->still = !clipped;
        }
        h->still = h->still && still_now;
        int recovered = !h->untrusted_seen || (double)(k - h->last_untrusted) * step >= p->settle_time_s
                        || h->still;
        int clean = recovered
                    && (!h->disturbed_seen || (double)(k - h->last_disturbed) * step >= p->axis_time_constant_s);
        recovered_of[j] = recovered;
        lc_vec3 axis_p, axis_c;
        double trust_p, trust_c;
        lc_body_side(p, step, h, 0, rel_p, nominal_p, clean, &axis_p, &trust_p);
        lc_body_side(p, step, h, 1, rel_c, lc_quat_rotate(r_cp, axis_p), clean, &axis_c, &trust_c);
        double trust = trust_p < trust_c ? trust_p : trust_c;
        lc_quat c_p = lc_body_between(nominal_p, axis_p);
        double cos_now = lc_body_dot(axis_c, nominal_c_long);
        cos_now = cos_now > 1.0 ? 1.0 : (cos_now < -1.0 ? -1.0 : cos_now);
        double tilt = acos(cos_now) - (0.5 * LC_BODY_PI - p->carrying_angle_rad);
        lc_vec3 about = lc_body_cross(axis_c, nominal_c_long);
        double about_norm = sqrt(lc_body_dot(about, about));
        about_norm = about_norm > 1e-12 ? about_norm : 1e-12;
        about = (lc_vec3){about.x / about_norm, about.y / about_norm, about.z / about_norm};
        lc_quat c_c = lc_body_axis_angle(about, -tilt);
        uint32_t node_of[2] = {pa, ch};
        lc_quat c_of[2] = {c_p, c_c};
        double t_of[2] = {trust * (double)p->parent_axis, trust};
        for (int s = 0; s < 2; ++s) {
            double cw = fabs(c_of[s].w);
            double angle = 2.0 * acos(cw > 1.0 ? 1.0 : cw);
            double t = angle <= p->max_correction_rad ? t_of[s] : 0.0;
            correction[node_of[s]] = lc_body_scale(c_of[s], t);
            conf[node_of[s]] = t;
        }
        if (p->heading) {
            lc_vec3 e_p = lc_quat_rotate(q[pa], axis_p), e_c = lc_quat_rotate(q[ch], axis_c);
            double level_p = hypot(e_p.x, e_p.y), level_c = hypot(e_c.x, e_c.y);
            int level = (level_p < level_c ? level_p : level_c) > 0.5 && both && trust > 0.0 && recovered;
            if (level) {
                double offset = atan2(e_c.x * e_p.y - e_c.y * e_p.x, e_c.x * e_p.x + e_c.y * e_p.y);
                double a = 1.0 - exp(-step / p->heading_time_constant_s);
                double zr = cos(offset), zi = sin(offset);
                double *y = h->heading_lowpass;
                if (!h->heading_started) { /* a running start: the first update is the phasor itself */
                    y[0] = zr;
                    y[1] = zi;
                    h->heading_started = 1;
                } else {
                    y[0] = a * zr + (1.0 - a) * y[0];
                    y[1] = a * zi + (1.0 - a) * y[1];
                }
            }
            double delta = 0.0;
            if (h->heading_started) delta = atan2(h->heading_lowpass[1], h->heading_lowpass[0]) * trust;
            double share = (dist[ch] + 0.02) / (dist[ch] + dist[pa] + 0.04);
            heading[ch] += share * delta;
            heading[pa] -= (1.0 - share) * delta;
        }
    }
    lc_quat mounting[LC_BODY_MAX_NODES], seg[LC_BODY_MAX_NODES];
    for (uint32_t i = 0; i < n; ++i) {
        mounting[i] = lc_quat_multiply(lc_body_quat(state->nominal[i]), lc_quat_conjugate(correction[i]));
        seg[i] = lc_quat_multiply(q[i], lc_quat_conjugate(mounting[i]));
        seg[i] = lc_quat_multiply(lc_body_axis_angle(lc_body_z, heading[i]), seg[i]);
    }
    if (p->joint_range) {
        for (uint32_t j = 0; j < state->hinges; ++j) {
            lc_body_hinge_state *h = &state->hinge[j];
            uint32_t pa = h->parent, ch = h->child;
            lc_vec3 v = lc_quat_rotate(lc_quat_multiply(lc_quat_conjugate(seg[pa]), seg[ch]), lc_body_z);
            double flexion = h->flexion_sign * atan2(v.x, v.z);
            double shortfall = known[pa] && known[ch] ? -p->hyperextension_rad - flexion : 0.0;
            if (!(shortfall <= p->max_correction_rad) || !recovered_of[j]) shortfall = 0.0; /* beyond: the orientations are wrong */
            if (shortfall > h->shortfall_rad) h->shortfall_rad = shortfall;
            double half = 0.5 * h->flexion_sign * h->shortfall_rad;
            lc_quat turn_c = lc_body_axis_angle(lc_body_y, half);
            lc_quat turn_p = lc_body_axis_angle(lc_body_y, -half);
            seg[ch] = lc_quat_multiply(seg[ch], turn_c);
            mounting[ch] = lc_quat_multiply(lc_quat_conjugate(turn_c), mounting[ch]);
            seg[pa] = lc_quat_multiply(seg[pa], turn_p);
            mounting[pa] = lc_quat_multiply(lc_quat_conjugate(turn_p), mounting[pa]);
        }
    }
    for (uint32_t i = 0; i < n; ++i) {
        if (known[i]) {
            lc_body_put(segment_wxyz + 4 * i, seg[i]);
        } else {
            for (int c = 0; c < 4; ++c) segment_wxyz[4 * i + (uint32_t)c] = (double)NAN;
        }
        if (mounting_wxyz) lc_body_put(mounting_wxyz + 4 * i, mounting[i]);
        if (heading_rad) heading_rad[i] = heading[i];
        if (confidence) confidence[i] = conf[i];
    }
    state->samples = k + 1;
    return LC_OK;
}

lc_status lc_body_batch(const lc_body_params *params, lc_body_state *state, size_t count,
                        const double *orientation_wxyz, const double *gyroscope_rad_s, const double *disturbance,
                        const uint8_t *saturated, double *segment_wxyz, double *mounting_wxyz, double *heading_rad,
                        double *confidence)
{
    if (!params || !state || (count > 0 && (!orientation_wxyz || !gyroscope_rad_s || !segment_wxyz)))
        return LC_ERR_ARGUMENT;
    if (state->nodes == 0 || state->nodes > LC_BODY_MAX_NODES || state->hinges > LC_BODY_MAX_HINGES)
        return LC_ERR_ARGUMENT;
    lc_status status = lc_body_check_params(params);
    if (status != LC_OK) return status;
    size_t n = state->nodes;
    for (size_t k = 0; k < count; ++k) {
        status = lc_body_update(params, state, orientation_wxyz + 4 * n * k, gyroscope_rad_s + 3 * n * k,
                                disturbance ? disturbance + n * k : NULL, saturated ? saturated + n * k : NULL,
                                segment_wxyz + 4 * n * k,
                                mounting_wxyz ? mounting_wxyz + 4 * n * k : NULL, heading_rad ? heading_rad + n * k : NULL,
                                confidence ? confidence + n * k : NULL);
        if (status != LC_OK) return status;
    }
    return LC_OK;
}
