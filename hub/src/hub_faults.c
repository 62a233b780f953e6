#include "hub_faults.h"

#include <math.h>
#include <string.h>

void lc_hub_sensor_watch_init(lc_hub_sensor_watch *watch, uint32_t stuck_after)
{
    memset(watch, 0, sizeof *watch);
    watch->stuck_after = stuck_after < 2 ? 2 : stuck_after;
}

const char *lc_hub_sensor_name(lc_hub_sensor sensor)
{
    switch (sensor) {
    case LC_HUB_ACCELEROMETER: return "accelerometer";
    case LC_HUB_GYROSCOPE: return "gyroscope";
    case LC_HUB_COMPASS: return "compass";
    case LC_HUB_SENSOR_COUNT: break;
    }
    return "unknown";
}

/* One reading of @p sensor: updates the stuck state and the event masks. */
static void reading(lc_hub_sensor_watch *w, lc_hub_sensor sensor, const int32_t value[3], bool saturated,
                    lc_hub_sensor_events *events)
{
    unsigned bit = 1u << (unsigned)sensor;
    bool same = w->has_last[sensor] && memcmp(w->last[sensor], value, sizeof w->last[sensor]) == 0;
    if (same) {
        if (w->same[sensor] < UINT32_MAX) w->same[sensor]++;
    } else {
        w->same[sensor] = 1;
        memcpy(w->last[sensor], value, sizeof w->last[sensor]);
        w->has_last[sensor] = true;
    }
    if (!w->stuck[sensor] && w->same[sensor] >= w->stuck_after) {
        w->stuck[sensor] = true;
        events->stuck |= bit;
    } else if (w->stuck[sensor] && !same) {
        w->stuck[sensor] = false;
        events->unstuck |= bit;
    }
    if (saturated && !w->saturated[sensor]) {
        w->saturated[sensor] = true;
        events->saturated |= bit;
    } else if (!saturated && w->saturated[sensor]) {
        w->saturated[sensor] = false;
        events->unsaturated |= bit;
    }
}

static bool gyro_axis_saturated(uint16_t count, double zero, double scale, uint16_t count_max)
{
    if (count == 0 || count >= count_max) return true;
    /* within one count of the part's full scale */
    return fabs(((double)count - zero) * scale) >= LC_HUB_GYRO_FULL_SCALE_RAD_S - scale;
}

lc_hub_sensor_events lc_hub_sensor_watch_packet(lc_hub_sensor_watch *watch, const lc_onbody_packet *packet,
                                                const lc_node_scales *scales)
{
    lc_hub_sensor_events events = {0, 0, 0, 0};
    int32_t value[3];
    bool saturated = false;
    for (unsigned k = 0; k < 3; k++) {
        value[k] = packet->accelerometer[k];
        if (packet->accelerometer[k] <= -4096 || packet->accelerometer[k] >= 4095) saturated = true;
    }
    reading(watch, LC_HUB_ACCELEROMETER, value, saturated, &events);
    if (packet->kind == LC_ONBODY_V2) return events;

    saturated = false;
    for (unsigned k = 0; k < 3; k++) {
        value[k] = packet->gyroscope[k];
        if (gyro_axis_saturated(packet->gyroscope[k], scales->gyroscope_zero[k], scales->gyroscope_scale[k],
                                scales->gyroscope_count_max))
            saturated = true;
    }
    reading(watch, LC_HUB_GYROSCOPE, value, saturated, &events);
    if (packet->kind != LC_ONBODY_V1_FULL) return events;

    value[0] = packet->heading;
    value[1] = packet->pitch;
    value[2] = packet->roll;
    reading(watch, LC_HUB_COMPASS, value, false, &events);
    return events;
}
