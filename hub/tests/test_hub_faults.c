/* The sensor watch: stuck sensors and saturation, each episode reported once at its start and end. */
#include <string.h>

#include "harness.h"
#include "hub_faults.h"

static lc_onbody_packet v1(lc_onbody_kind kind, int16_t ax, uint16_t gx, uint16_t heading)
{
    lc_onbody_packet p;
    memset(&p, 0, sizeof p);
    p.kind = kind;
    p.id = 0x10;
    p.accelerometer[0] = ax;
    p.accelerometer[1] = 3;
    p.accelerometer[2] = -256;
    p.gyroscope[0] = gx;
    p.gyroscope[1] = 382;
    p.gyroscope[2] = 381;
    p.heading = heading;
    return p;
}

int main(void)
{
    lc_node_scales scales = lc_node_scales_default();
    lc_hub_sensor_watch w;
    lc_hub_sensor_watch_init(&w, 5);
    lc_hub_sensor_events e;

    /* A live accelerometer (x changes) and a gyroscope constant for 5 readings: stuck at the 5th. */
    for (int k = 0; k < 4; k++) {
        lc_onbody_packet p = v1(LC_ONBODY_V1_HALF, (int16_t)(k % 2), 380, 0);
        e = lc_hub_sensor_watch_packet(&w, &p, &scales);
        CHECK_EQ_INT(e.stuck, 0);
    }
    lc_onbody_packet p = v1(LC_ONBODY_V1_HALF, 9, 380, 0);
    e = lc_hub_sensor_watch_packet(&w, &p, &scales);
    CHECK_EQ_INT(e.stuck, 1u << LC_HUB_GYROSCOPE);
    e = lc_hub_sensor_watch_packet(&w, &p, &scales); /* the accelerometer's first repeat; gyroscope already reported */
    CHECK_EQ_INT(e.stuck, 0);
    CHECK(w.stuck[LC_HUB_GYROSCOPE]);
    p.gyroscope[2] = 383; /* one axis moves: unstuck */
    e = lc_hub_sensor_watch_packet(&w, &p, &scales);
    CHECK_EQ_INT(e.unstuck, 1u << LC_HUB_GYROSCOPE);
    CHECK(!w.stuck[LC_HUB_GYROSCOPE]);

    /* The compass counts its own readings: only full packets carry it. */
    lc_hub_sensor_watch_init(&w, 3);
    unsigned compass_stuck_at = 0;
    for (unsigned k = 1; k <= 12; k++) {
        lc_onbody_packet q = v1(k % 4 == 0 ? LC_ONBODY_V1_FULL : LC_ONBODY_V1_HALF, (int16_t)k,
                                (uint16_t)(370 + k), 1234);
        e = lc_hub_sensor_watch_packet(&w, &q, &scales);
        if (e.stuck & (1u << LC_HUB_COMPASS)) compass_stuck_at = k;
        CHECK_EQ_INT(e.stuck & ~(1u << LC_HUB_COMPASS), 0);
    }
    CHECK_EQ_INT(compass_stuck_at, 12); /* the third full packet */

    /* Saturation: accelerometer rails, gyroscope ADC rails and the part's full scale. */
    lc_hub_sensor_watch_init(&w, 100);
    p = v1(LC_ONBODY_V1_HALF, 4095, 380, 0);
    e = lc_hub_sensor_watch_packet(&w, &p, &scales);
    CHECK_EQ_INT(e.saturated, 1u << LC_HUB_ACCELEROMETER);
    p.accelerometer[0] = -4096;
    e = lc_hub_sensor_watch_packet(&w, &p, &scales); /* still saturated: nothing new */
    CHECK_EQ_INT(e.saturated, 0);
    CHECK_EQ_INT(e.unsaturated, 0);
    p.accelerometer[0] = 100;
    e = lc_hub_sensor_watch_packet(&w, &p, &scales);
    CHECK_EQ_INT(e.unsaturated, 1u << LC_HUB_ACCELEROMETER);
    /* 300 deg/s from the zero-rate count at the node's scale, one count short of it, and beyond */
    double counts_full_scale = LC_HUB_GYRO_FULL_SCALE_RAD_S / scales.gyroscope_scale[0];
    p.gyroscope[0] = (uint16_t)(scales.gyroscope_zero[0] + counts_full_scale - 2.0);
    e = lc_hub_sensor_watch_packet(&w, &p, &scales);
    CHECK_EQ_INT(e.saturated, 0);
    p.gyroscope[0] = (uint16_t)(scales.gyroscope_zero[0] + counts_full_scale + 0.5);
    e = lc_hub_sensor_watch_packet(&w, &p, &scales);
    CHECK_EQ_INT(e.saturated, 1u << LC_HUB_GYROSCOPE);
    p.gyroscope[0] = 380;
    e = lc_hub_sensor_watch_packet(&w, &p, &scales);
    CHECK_EQ_INT(e.unsaturated, 1u << LC_HUB_GYROSCOPE);
    p.gyroscope[1] = 0; /* ADC rail */
    e = lc_hub_sensor_watch_packet(&w, &p, &scales);
    CHECK_EQ_INT(e.saturated, 1u << LC_HUB_GYROSCOPE);

    /* v2 packets: the accelerometer only. */
    lc_hub_sensor_watch_init(&w, 2);
    lc_onbody_packet v = v1(LC_ONBODY_V2, 7, 0, 0);
    e = lc_hub_sensor_watch_packet(&w, &v, &scales);
    CHECK_EQ_INT(e.saturated, 0);
    e = lc_hub_sensor_watch_packet(&w, &v, &scales);
    CHECK_EQ_INT(e.stuck, 1u << LC_HUB_ACCELEROMETER);
    CHECK(!w.has_last[LC_HUB_GYROSCOPE]);
    CHECK(strcmp(lc_hub_sensor_name(LC_HUB_COMPASS), "compass") == 0);
    return lc_test_finish("test_hub_faults");
}
