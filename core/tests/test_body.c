/* The body-model estimator: its checks, batch against per-sample updates,
 * a copied state continuing bit for bit, a child node's tilt against its
 * limb learned from the hinge (the segment's long axis against the one the
 * motion was built with), and a joint kept from extending beyond straight. */
#include <math.h>
#include <string.h>

#include "harness.h"
#include "loomcap/body.h"
#include "loomcap/quaternion.h"

#define RATE 50.0
#define SAMPLES 2000 /* 40 s */

static const double identity2[8] = {1, 0, 0, 0, 1, 0, 0, 0};
static const uint32_t one_hinge[2] = {0, 1};
static const double elbow_sign[1] = {1.0}, knee_sign[1] = {-1.0};

/* Parent fixed at the identity; child segment Ry(flexion(t)); the child node
 * mounted tilted by mount_tilt about x. q: 2 x 4, g: 2 x 3 per sample. */
static void elbow(int k, double mount_tilt, double mean, double amplitude, double *q, double *g, lc_quat *segment)
{
    double t = (double)k / RATE, f = 2.0 * 3.14159265358979323846 * 0.35;
    double flexion = mean + amplitude * sin(f * t), rate = amplitude * f * cos(f * t);
    lc_quat seg = {cos(0.5 * flexion), 0.0, sin(0.5 * flexion), 0.0};
    lc_quat mount = {cos(0.5 * mount_tilt), sin(0.5 * mount_tilt), 0.0, 0.0};
    lc_quat node = lc_quat_multiply(seg, mount);
    lc_vec3 y_rate = {0.0, rate, 0.0};
    lc_vec3 w = lc_quat_rotate(lc_quat_conjugate(mount), y_rate); /* node frame */
    double parent[4] = {1, 0, 0, 0};
    memcpy(q, parent, sizeof parent);
    q[4] = node.w, q[5] = node.x, q[6] = node.y, q[7] = node.z;
    g[0] = g[1] = g[2] = 0.0;
    g[3] = w.x, g[4] = w.y, g[5] = w.z;
    *segment = seg;
}

int main(int argc, char **argv)
{
    (void)argc;
    (void)argv;
    lc_body_params p = lc_body_default_params();
    CHECK_EQ_INT(lc_body_check_params(&p), LC_OK);
    CHECK_EQ_INT(lc_body_check_params(NULL), LC_ERR_ARGUMENT);
    lc_body_params bad = p;
    bad.axis_time_constant_s = 0.0;
    CHECK_EQ_INT(lc_body_check_params(&bad), LC_ERR_CONFIG);
    bad = p, bad.max_planarity = (double)NAN;
    CHECK_EQ_INT(lc_body_check_params(&bad), LC_ERR_CONFIG);
    bad = p, bad.hyperextension_rad = 2.0;
    CHECK_EQ_INT(lc_body_check_params(&bad), LC_ERR_CONFIG);
    bad = p, bad.heading = 2;
    CHECK_EQ_INT(lc_body_check_params(&bad), LC_ERR_CONFIG);

    static lc_body_state state, copy, other;
    CHECK_EQ_INT(lc_body_init(&state, 0, identity2, 0, NULL, NULL, 0.02), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(lc_body_init(&state, LC_BODY_MAX_NODES + 1, identity2, 0, NULL, NULL, 0.02), LC_ERR_ARGUMENT);
    const uint32_t out_of_range[2] = {0, 2}, twice[2] = {1, 1};
    CHECK_EQ_INT(lc_body_init(&state, 2, identity2, 1, out_of_range, elbow_sign, 0.02), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(lc_body_init(&state, 2, identity2, 1, twice, elbow_sign, 0.02), LC_ERR_ARGUMENT);
    const double zero_mount[8] = {1, 0, 0, 0, 0, 0, 0, 0};
    CHECK_EQ_INT(lc_body_init(&state, 2, zero_mount, 1, one_hinge, elbow_sign, 0.02), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(lc_body_init(&state, 2, identity2, 1, one_hinge, elbow_sign, 0.0), LC_ERR_ARGUMENT);
    const double no_sign[1] = {0.5};
    CHECK_EQ_INT(lc_body_init(&state, 2, identity2, 1, one_hinge, no_sign, 0.02), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(lc_body_init(&state, 2, identity2, 1, one_hinge, NULL, 0.02), LC_ERR_ARGUMENT);
    CHECK_EQ_INT(lc_body_init(&state, 2, identity2, 1, one_hinge, elbow_sign, 1.0 / RATE), LC_OK);

    /* the tilt is learned: the child segment's long axis ends within 1 deg of the truth (nominal: 11.5 deg) */
    static double q[SAMPLES][8], g[SAMPLES][6], seg_batch[SAMPLES][8], seg_step[8], mount[8], head[2], conf[2];
    lc_quat truth[SAMPLES];
    for (int k = 0; k < SAMPLES; ++k) elbow(k, 0.2, 0.9, 0.7, q[k], g[k], &truth[k]);
    CHECK_EQ_INT(lc_body_init(&state, 2, identity2, 1, one_hinge, elbow_sign, 1.0 / RATE), LC_OK);
    CHECK_EQ_INT(lc_body_batch(&p, &state, SAMPLES, &q[0][0], &g[0][0], NULL, NULL, &seg_batch[0][0], NULL, NULL, NULL),
                 LC_OK);
    lc_quat last = {seg_batch[SAMPLES - 1][4], seg_batch[SAMPLES - 1][5], seg_batch[SAMPLES - 1][6],
                    seg_batch[SAMPLES - 1][7]};
    lc_vec3 z = {0.0, 0.0, 1.0}, a = lc_quat_rotate(last, z), b = lc_quat_rotate(truth[SAMPLES - 1], z);
    double error = acos(fmin(1.0, a.x * b.x + a.y * b.y + a.z * b.z));
    CHECK(error < 1.0 * 3.14159265358979323846 / 180.0);

    /* per-sample updates are the batch, bit for bit; a copy taken half way continues the same */
    CHECK_EQ_INT(lc_body_init(&other, 2, identity2, 1, one_hinge, elbow_sign, 1.0 / RATE), LC_OK);
    int same = 1;
    for (int k = 0; k < SAMPLES; ++k) {
        if (k == SAMPLES / 2) copy = other;
        CHECK_EQ_INT(lc_body_update(&p, &other, q[k], g[k], NULL, NULL, seg_step, mount, head, conf), LC_OK);
        same &= memcmp(seg_step, seg_batch[k], sizeof seg_step) == 0;
    }
    CHECK(same);
    for (int k = SAMPLES / 2; k < SAMPLES; ++k)
        CHECK_EQ_INT(lc_body_update(&p, &copy, q[k], g[k], NULL, NULL, seg_step, NULL, NULL, NULL), LC_OK);
    CHECK(memcmp(seg_step, seg_batch[SAMPLES - 1], sizeof seg_step) == 0);
    CHECK(conf[1] == 1.0 && conf[0] == 0.0);

    /* a bad call leaves the state as it was */
    lc_body_state before = other;
    bad = p, bad.max_disturbance = -1.0;
    CHECK_EQ_INT(lc_body_update(&bad, &other, q[0], g[0], NULL, NULL, seg_step, NULL, NULL, NULL), LC_ERR_CONFIG);
    CHECK_EQ_INT(lc_body_update(&p, &other, NULL, g[0], NULL, NULL, seg_step, NULL, NULL, NULL), LC_ERR_ARGUMENT);
    CHECK(memcmp(&before, &other, sizeof before) == 0);

    /* an unknown node gives NaN for its segment and leaves its neighbour's */
    double unknown[8];
    memcpy(unknown, q[10], sizeof unknown);
    unknown[4] = (double)NAN;
    CHECK_EQ_INT(lc_body_update(&p, &other, unknown, g[10], NULL, NULL, seg_step, NULL, NULL, NULL), LC_OK);
    CHECK(isnan(seg_step[4]) && isfinite(seg_step[0]));

    /* joint range: nodes whose orientations say the elbow is 10 deg beyond straight are brought back to it */
    lc_body_params range = p;
    range.min_excursion_rad = 1e9; /* no axis learning: the range alone */
    range.heading = 0;
    CHECK_EQ_INT(lc_body_init(&state, 2, identity2, 1, one_hinge, elbow_sign, 1.0 / RATE), LC_OK);
    double flexion_min = 1.0;
    for (int k = 0; k < 500; ++k) {
        double qq[8], gg[6], s[8];
        lc_quat unused;
        elbow(k, 0.0, 0.3, 0.475, qq, gg, &unused); /* down to -0.175 rad */
        CHECK_EQ_INT(lc_body_update(&range, &state, qq, gg, NULL, NULL, s, NULL, NULL, NULL), LC_OK);
        lc_quat sp = {s[0], s[1], s[2], s[3]}, sc = {s[4], s[5], s[6], s[7]};
        lc_vec3 v = lc_quat_rotate(lc_quat_multiply(lc_quat_conjugate(sp), sc), z);
        double flexion = atan2(v.x, v.z);
        if (k > 100 && flexion < flexion_min) flexion_min = flexion;
    }
    CHECK_NEAR(flexion_min, 0.0, 1e-9);
    CHECK_NEAR(state.hinge[0].shortfall_rad, 0.175, 1e-3);

    /* a clipped gyroscope's orientations teach the range nothing until settle_time_s after */
    CHECK_EQ_INT(lc_body_init(&state, 2, identity2, 1, one_hinge, elbow_sign, 1.0 / RATE), LC_OK);
    for (int k = 0; k < 500; ++k) {
        double qq[8], gg[6], s[8];
        lc_quat unused;
        elbow(k, 0.0, 0.3, 0.475, qq, gg, &unused);
        const uint8_t clipped[2] = {0, (uint8_t)(k < 150)};
        CHECK_EQ_INT(lc_body_update(&range, &state, qq, gg, NULL, clipped, s, NULL, NULL, NULL), LC_OK);
        if (k == 190) CHECK(state.hinge[0].shortfall_rad == 0.0); /* the trough at 2.14 s was within 1 s of it */
    }
    CHECK_NEAR(state.hinge[0].shortfall_rad, 0.175, 1e-3); /* the next trough, at 5 s, is learned */

    /* a still start is settled at once: nodes at rest reading the elbow 0.1 rad beyond straight */
    CHECK_EQ_INT(lc_body_init(&state, 2, identity2, 1, one_hinge, elbow_sign, 1.0 / RATE), LC_OK);
    {
        double qq[8], gg[6], s[8];
        lc_quat unused;
        elbow(0, 0.0, -0.1, 0.0, qq, gg, &unused);
        CHECK_EQ_INT(lc_body_update(&range, &state, qq, gg, NULL, NULL, s, NULL, NULL, NULL), LC_OK);
        CHECK_NEAR(state.hinge[0].shortfall_rad, 0.1, 1e-12);
        gg[3] = 0.2; /* the same start turning at 0.2 rad/s: nothing learned in its first second */
        CHECK_EQ_INT(lc_body_init(&state, 2, identity2, 1, one_hinge, elbow_sign, 1.0 / RATE), LC_OK);
        for (int k = 0; k < 50; ++k) /* samples 0..49: less than 1 s after the start */
            CHECK_EQ_INT(lc_body_update(&range, &state, qq, gg, NULL, NULL, s, NULL, NULL, NULL), LC_OK);
        CHECK(state.hinge[0].shortfall_rad == 0.0);
        CHECK_EQ_INT(lc_body_update(&range, &state, qq, gg, NULL, NULL, s, NULL, NULL, NULL), LC_OK);
        CHECK_NEAR(state.hinge[0].shortfall_rad, 0.1, 1e-12);
    }

    /* a knee flexes the other way: the same motion mirrored (flexion about -y) is held at straight too, and
     * its flexion (the mirrored elbow's) is no extension at all for a hinge of the elbow's sign */
    lc_body_state knee;
    CHECK_EQ_INT(lc_body_init(&knee, 2, identity2, 1, one_hinge, knee_sign, 1.0 / RATE), LC_OK);
    CHECK_EQ_INT(lc_body_init(&state, 2, identity2, 1, one_hinge, elbow_sign, 1.0 / RATE), LC_OK);
    double knee_min = 1.0;
    for (int k = 0; k < 500; ++k) {
        double qq[8], gg[6], s[8];
        lc_quat unused;
        elbow(k, 0.0, -0.3, 0.475, qq, gg, &unused); /* flexion about y from +0.175 rad down to -0.775 */
        CHECK_EQ_INT(lc_body_update(&range, &knee, qq, gg, NULL, NULL, s, NULL, NULL, NULL), LC_OK);
        lc_quat sp = {s[0], s[1], s[2], s[3]}, sc = {s[4], s[5], s[6], s[7]};
        lc_vec3 v = lc_quat_rotate(lc_quat_multiply(lc_quat_conjugate(sp), sc), z);
        double flexion = -atan2(v.x, v.z);
        if (k > 100 && flexion < knee_min) knee_min = flexion;
        CHECK_EQ_INT(lc_body_update(&range, &state, qq, gg, NULL, NULL, s, NULL, NULL, NULL), LC_OK);
    }
    CHECK_NEAR(knee_min, 0.0, 1e-9);
    CHECK_NEAR(knee.hinge[0].shortfall_rad, 0.175, 1e-3);
    CHECK(state.hinge[0].shortfall_rad > 0.4); /* with the elbow's sign a knee's bend reads as over 23 deg beyond straight */
    return lc_test_finish("test_body");
}
