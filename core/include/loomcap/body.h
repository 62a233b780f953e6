/**
 * @file body.h
 * @brief The body-model estimator: segment orientations q_segment->G of a
 *        garment from its nodes' q_node->G (a per-node filter's), their
 *        gyroscopes and their field disturbances, through the body's hinges.
 *
 * Per hinge (elbow, knee: a parent node and a child node), each sample: the
 * relative angular rate's exponentially forgetting second moment gives the
 * hinge axis in each node's frame (Seel et al. 2014); where trusted it turns
 * the nodes' mounting q_node->segment away from the layout's (the cloth as a
 * random walk), the two segments' headings are turned to agree on the axis
 * in G, and the hinge is kept from extending beyond straight. A hinge learns
 * nothing while a node's field is disturbed (its axis), nor before its
 * nodes' orientations have settled: known and unclipped for settle_time_s,
 * or still since (axis, heading and range); it holds what it learned. The same
 * estimator as loomcap.study.body_model.estimate_body, which sets it up;
 * frames and figures: docs/calibration.md, "Body model".
 *
 * Frames: G NED; segment frames x anterior, y right (a hinge's axis in its
 * parent segment), z down the limb. Quaternions Hamilton (w, x, y, z).
 *
 * Settings (lc_body_params) are apart from the state; the state is plain
 * data: copying it saves it and the estimator continues bit for bit. Nothing
 * allocates, does I/O or keeps global state.
 */
#ifndef LOOMCAP_BODY_H
#define LOOMCAP_BODY_H

#include <stddef.h>
#include <stdint.h>

#include "loomcap/status.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Largest number of nodes and of hinges of one garment. */
#define LC_BODY_MAX_NODES 32
#define LC_BODY_MAX_HINGES 8

/** Settings; lc_body_default_params() gives the defaults in parentheses. */
typedef struct lc_body_params {
    double axis_time_constant_s;    /**< Forgetting time constant of the hinge axis's second moment, s (10). */
    double min_excursion_rad;       /**< rms angle turned over one time constant below which an axis is not trusted; full trust at twice it, rad (0.35). */
    double max_planarity;           /**< sqrt(lambda2/lambda1) of the moment above which the motion is no hinge motion, 1 (0.5). */
    double max_correction_rad;      /**< Largest mounting or range correction accepted, rad (0.4363, 25 deg). */
    double carrying_angle_rad;      /**< Angle of a child segment's long axis from the hinge axis's normal plane, rad, |.| < pi/2 (0). */
    double max_disturbance;         /**< A node's field disturbance above which its hinge learns nothing, rad (0.2). */
    double heading_time_constant_s; /**< Time constant of the low-pass on a hinge's heading disagreement, s (2). */
    double hyperextension_rad;      /**< How far a hinge may extend beyond straight, rad, in [0, pi/2) (0). */
    double settle_time_s;           /**< Time a hinge's nodes must have been known and unclipped before it learns (axis, heading, range), s (1: the per-node filter's start-up and its recovery after clipping, docs/fusion.md "Fast motion"). */
    double still_rate_rad_s;        /**< A start (or a return) during which both nodes turn no faster than this is settled at once: their filters level on gravity, rad/s (0.1, assumed). */
    int parent_axis;                /**< 1: also turn the parent node's mounting onto the axis (0). */
    int heading;                    /**< 1: apply the chain's heading agreement (1). */
    int joint_range;                /**< 1: keep the hinges within their range (1). */
} lc_body_params;

/** The recursion of one hinge. */
typedef struct lc_body_hinge_state {
    uint32_t parent, child;          /**< Node indexes. */
    double flexion_sign;             /**< +1 where flexing turns the child's long axis toward the parent's +x (elbows), -1 toward -x (knees). */
    double moment[2][9];             /**< Second moment of the relative rate, parent's and child's node frame, row-major, rad^2/s. */
    double held_axis[2][3];          /**< The last fully trusted axis, node frames, 1. */
    int held[2];                     /**< 1 once an axis has been fully trusted. */
    int disturbed_seen;              /**< 1 once a sample had a node's disturbance >= max_disturbance. */
    uint64_t last_disturbed;         /**< Index of that latest sample. */
    int untrusted_seen;              /**< 1 once a sample had a node unknown or its gyroscope clipped (the start counts). */
    uint64_t last_untrusted;         /**< Index of that latest sample. */
    int still;                       /**< 1 while both nodes have turned no faster than still_rate_rad_s since that sample. */
    double heading_lowpass[2];       /**< Low-pass of the disagreement's unit phasor (re, im), 1. */
    int heading_started;             /**< 1 once the low-pass has had an update. */
    double shortfall_rad;            /**< Largest accepted extension beyond the range so far, rad (>= 0). */
} lc_body_hinge_state;

/** The garment's structure and the estimator's state. */
typedef struct lc_body_state {
    uint32_t nodes;                                  /**< Number of nodes. */
    uint32_t hinges;                                 /**< Number of hinges. */
    double step_s;                                   /**< Sample interval, s. */
    double nominal[LC_BODY_MAX_NODES][4];            /**< The layout's q_node->segment per node (unit). */
    lc_body_hinge_state hinge[LC_BODY_MAX_HINGES];   /**< Per hinge. */
    uint64_t samples;                                /**< Samples processed. */
} lc_body_state;

/** The default settings. */
lc_body_params lc_body_default_params(void);

/** @return LC_OK; LC_ERR_ARGUMENT for NULL; LC_ERR_CONFIG when a time constant, min_excursion_rad,
 *  max_planarity, max_correction_rad, max_disturbance, settle_time_s, still_rate_rad_s is not finite and > 0,
 *  carrying_angle_rad or
 *  hyperextension_rad out of range, or a switch not 0 or 1. */
LC_WARN_UNUSED lc_status lc_body_check_params(const lc_body_params *params);

/**
 * Sets up a garment: `nodes` nodes with their layout mountings `nominal_wxyz`
 * (nodes x 4, normalised here), `hinges` hinges given as (parent, child)
 * node indexes in `hinge_nodes` (2 x hinges) with each hinge's flexion sign in
 * `flexion_sign` (hinges values, +1 or -1: which way the child's long axis
 * turns about the parent's y when the joint flexes), sampled every `step_s` s.
 * @return LC_OK; LC_ERR_ARGUMENT for NULL pointers, nodes of 0 or above
 *         LC_BODY_MAX_NODES, hinges above LC_BODY_MAX_HINGES, a node index out
 *         of range, a node in two hinges or both ends of one, a mounting not
 *         finite or of zero norm, a flexion sign not +1 or -1, or a step not finite and > 0.
 */
LC_WARN_UNUSED lc_status lc_body_init(lc_body_state *state, uint32_t nodes, const double *nominal_wxyz,
                                      uint32_t hinges, const uint32_t *hinge_nodes, const double *flexion_sign,
                                      double step_s);

/**
 * Processes one sample of every node.
 *
 * @param orientation_wxyz  nodes x 4, q_node->G; a row with a NaN (or its
 *                          gyroscope row with one) is a node unknown now.
 * @param gyroscope_rad_s   nodes x 3, node frame, rad/s.
 * @param disturbance       nodes, each node's field disturbance (rad, >= 0), or NULL for none.
 * @param saturated         nodes, 1 where a node's gyroscope was clipped (its filter's flag), or NULL for none.
 * @param segment_wxyz      nodes x 4 out, q_segment->G; NaN for unknown nodes.
 * @param mounting_wxyz     nodes x 4 out, the estimated q_node->segment, or NULL.
 * @param heading_rad       nodes out, the chain's turn about down of each segment, rad, or NULL.
 * @param confidence        nodes out, 0..1, how much of the hinge correction was applied, or NULL.
 * @return LC_OK; LC_ERR_ARGUMENT for a NULL required pointer; LC_ERR_CONFIG for
 *         invalid params. The state is untouched on any error.
 */
LC_WARN_UNUSED lc_status lc_body_update(const lc_body_params *params, lc_body_state *state,
                                        const double *orientation_wxyz, const double *gyroscope_rad_s,
                                        const double *disturbance, const uint8_t *saturated, double *segment_wxyz,
                                        double *mounting_wxyz, double *heading_rad, double *confidence);

/**
 * count samples, exactly as count calls of lc_body_update: every array is the
 * per-sample one of lc_body_update stacked on axis 0 (time), row-major.
 * @return LC_OK or the first error (nothing processed then).
 */
LC_WARN_UNUSED lc_status lc_body_batch(const lc_body_params *params, lc_body_state *state, size_t count,
                                       const double *orientation_wxyz, const double *gyroscope_rad_s,
                                       const double *disturbance, const uint8_t *saturated, double *segment_wxyz,
                                       double *mounting_wxyz, double *heading_rad, double *confidence);

#ifdef __cplusplus
}
#endif

#endif /* LOOMCAP_BODY_H */
