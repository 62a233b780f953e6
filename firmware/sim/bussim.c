/*
 * On-body bus simulation: see bussim.h.
 */
#include "bussim.h"

#include <math.h>
#include <string.h>

#define BUSSIM_PI 3.14159265358979323846
#define BUSSIM_MAX_CLOCK_ERROR_PPM 1e5 /* |drift| + wander, ppm: keeps the crystal monotonic */

lc_i2c_timing lc_i2c_timing_measured(void)
{
    lc_i2c_timing t = {19.40e-6, 1.26e-6, 1.20e-6, 1.50e-6, 19.70e-6, 19.80e-6, 18.91e-6};
    return t;
}

lc_i2c_timing lc_i2c_timing_ideal(void)
{
    lc_i2c_timing t = {1.3e-6, 1.3e-6, 0.6e-6, 0.6e-6, 0.0, 0.0, 0.0};
    return t;
}

lc_status lc_i2c_timing_validate(const lc_i2c_timing *timing)
{
    if (!timing) return LC_ERR_ARGUMENT;
    const double values[7] = {timing->t_buf,      timing->t_low,     timing->t_high,
                              timing->t_su_stop,  timing->t_byte_buf, timing->t_su_addr,
                              timing->t_data_stop};
    for (size_t i = 0; i < 7; i++)
        if (!isfinite(values[i]) || values[i] < 0.0) return LC_ERR_CONFIG;
    if (!(timing->t_high + timing->t_low > 0.0)) return LC_ERR_CONFIG;
    return LC_OK;
}

double lc_i2c_byte_time(const lc_i2c_timing *timing)
{
    return 9.0 * (timing->t_high + timing->t_low);
}

double lc_i2c_transaction_time(const lc_i2c_timing *timing, size_t data_bytes)
{
    double t_byte = lc_i2c_byte_time(timing);
    return (t_byte + timing->t_byte_buf) * (double)data_bytes + t_byte + timing->t_data_stop +
           timing->t_su_stop + timing->t_su_addr + timing->t_buf;
}

lc_bussim_config lc_bussim_default_config(void)
{
    lc_bussim_config config;
    memset(&config, 0, sizeof config);
    config.timing = lc_i2c_timing_measured();
    config.sync_rate_hz = 50.0;
    config.timer_address = 0x0A;
    config.version = LC_NODE_PACKET_V1;
    config.late_policy = LC_NODE_LATE_DELAY;
    config.max_write_attempts = 3;
    config.scales = lc_node_scales_default();
    config.thesis = lc_thesis_default_settings();
    config.filter = LC_NODE_FILTER_THESIS;
    config.fusion = lc_fusion_default_params();
    config.bridge_acknowledges = true;
    return config;
}

size_t lc_bussim_bridge_capacity(size_t samples, size_t nodes)
{
    return samples * (LC_BRIDGE_FRAME_MAX_SIZE(LC_SYNC_MESSAGE_SIZE) +
                      nodes * LC_BRIDGE_FRAME_MAX_SIZE(LC_ONBODY_MAX_SIZE));
}

double lc_bussim_true_time(double local_s, double drift_ppm, double wander_ppm,
                           double wander_period_s)
{
    double rate = 1.0 + drift_ppm * 1e-6;
    double t = local_s / rate;
    if (!(wander_ppm > 0.0) || !(wander_period_s > 0.0)) return t;
    double omega = 2.0 * BUSSIM_PI / wander_period_s;
    for (int i = 0; i < 8; i++) {
        double local = t * rate + wander_ppm * 1e-6 * (1.0 - cos(omega * t)) / omega;
        double slope = rate + wander_ppm * 1e-6 * sin(omega * t);
        double step = (local - local_s) / slope;
        t -= step;
        if (fabs(step) <= 1e-15 * (fabs(t) + 1e-9)) break;
    }
    return t;
}

lc_status lc_bussim_validate(const lc_bussim_config *config)
{
    if (!config) return LC_ERR_ARGUMENT;
    lc_status status = lc_i2c_timing_validate(&config->timing);
    if (status != LC_OK) return status;
    if (!isfinite(config->sync_rate_hz) || !(config->sync_rate_hz > 0.0)) return LC_ERR_CONFIG;
    if (!isfinite(config->drift_ppm) || !isfinite(config->wander_ppm) || config->wander_ppm < 0.0 ||
        fabs(config->drift_ppm) + config->wander_ppm > BUSSIM_MAX_CLOCK_ERROR_PPM)
        return LC_ERR_CONFIG;
    if (config->wander_ppm > 0.0 &&
        (!isfinite(config->wander_period_s) || !(config->wander_period_s > 0.0)))
        return LC_ERR_CONFIG;
    if (!isfinite(config->node_read_time_s) || config->node_read_time_s < 0.0)
        return LC_ERR_CONFIG;
    if (config->node_count == 0 || config->node_count > (LC_NODE_ID_MAX - LC_NODE_ID_MIN + 1))
        return LC_ERR_CONFIG;
    lc_sync_timer_settings timer = {config->timer_address, config->sync_rate_hz, 0};
    status = lc_sync_timer_settings_validate(&timer);
    if (status != LC_OK) return status;
    if (!config->node_ids) return LC_ERR_ARGUMENT;
    bool seen[128] = {false};
    seen[config->timer_address & 0x7Fu] = true;
    for (size_t i = 0; i < config->node_count; i++) {
        lc_node_settings settings = lc_node_default_settings(config->node_ids[i]);
        settings.version = config->version;
        settings.late_policy = config->late_policy;
        settings.max_write_attempts = config->max_write_attempts;
        settings.sync_rate_hz = config->sync_rate_hz;
        settings.scales = config->scales;
        settings.thesis = config->thesis;
        settings.filter = config->filter;
        settings.fusion = config->fusion;
        settings.declination_rad = config->declination_rad;
        status = lc_node_settings_validate(&settings);
        if (status != LC_OK) return status;
        uint8_t id = config->node_ids[i];
        if (seen[id]) return LC_ERR_CONFIG;
        seen[id] = true;
    }
    if (config->sample_count == 0) return LC_OK;
    if (!config->gyroscope || !config->accelerometer || !config->compass || !config->new_reading)
        return LC_ERR_ARGUMENT;
    bool magnetometer = config->version == LC_NODE_PACKET_V3 ||
                        (config->version == LC_NODE_PACKET_V2 && config->filter == LC_NODE_FILTER_FUSION);
    if (magnetometer && !config->magnetometer) return LC_ERR_ARGUMENT;
    size_t rows = config->sample_count * config->node_count;
    for (size_t r = 0; r < rows; r++) {
        for (size_t axis = 0; axis < 3; axis++) {
            if (config->gyroscope[3 * r + axis] > LC_GYRO_COUNT_MAX) return LC_ERR_RANGE;
            int16_t a = config->accelerometer[3 * r + axis];
            if (a < LC_ACCEL_COUNT_MIN || a > LC_ACCEL_COUNT_MAX) return LC_ERR_RANGE;
        }
        const int16_t *c = &config->compass[3 * r];
        if (c[0] < 0 || c[0] > LC_HEADING_MAX) return LC_ERR_RANGE;
        if (c[1] < -LC_PITCH_LIMIT || c[1] > LC_PITCH_LIMIT) return LC_ERR_RANGE;
        if (c[2] < -LC_ROLL_LIMIT || c[2] > LC_ROLL_LIMIT) return LC_ERR_RANGE;
        if (config->magnetometer)
            for (size_t axis = 0; axis < 3; axis++) {
                int16_t m = config->magnetometer[3 * r + axis];
                if (m < -LC_MAGNETOMETER_COUNT_LIMIT || m > LC_MAGNETOMETER_COUNT_LIMIT) return LC_ERR_RANGE;
            }
    }
    return LC_OK;
}

/* ---- The running simulation ---------------------------------------------- */

typedef struct bussim_run {
    const lc_bussim_config *config;
    lc_bussim_node *nodes;
    double now_s;        /* simulated true time */
    size_t sample;       /* index of the pulse being delivered */
    /* the sync timer as a master */
    lc_sync_timer_settings timer_settings;
    lc_sync_timer_state timer;
    lc_node_hal timer_hal;
    bool timer_requested;
    double timer_request_time_s;
    const uint8_t *timer_request_data;
    size_t timer_request_length;
    uint8_t timer_request_address;
    double timer_poll_time_s;
} bussim_run;

static lc_bussim_node *sim_node(void *context) { return (lc_bussim_node *)context; }
static bussim_run *sim_of(void *context) { return (bussim_run *)sim_node(context)->run; }

static lc_status sim_init_ok(void *context)
{
    (void)context;
    return LC_OK;
}

static size_t sim_row(void *context)
{
    lc_bussim_node *node = sim_node(context);
    bussim_run *run = sim_of(context);
    return run->sample * run->config->node_count + node->index;
}

static lc_status sim_read_accelerometer(void *context, int16_t counts[3])
{
    const int16_t *src = &sim_of(context)->config->accelerometer[3 * sim_row(context)];
    counts[0] = src[0];
    counts[1] = src[1];
    counts[2] = src[2];
    return LC_OK;
}

static lc_status sim_read_gyroscope(void *context, uint16_t counts[3])
{
    const uint16_t *src = &sim_of(context)->config->gyroscope[3 * sim_row(context)];
    counts[0] = src[0];
    counts[1] = src[1];
    counts[2] = src[2];
    return LC_OK;
}

static lc_status sim_read_compass(void *context, lc_compass_reading *reading)
{
    size_t row = sim_row(context);
    const lc_bussim_config *config = sim_of(context)->config;
    const int16_t *src = &config->compass[3 * row];
    reading->heading = (uint16_t)src[0];
    reading->pitch = src[1];
    reading->roll = src[2];
    reading->is_new = config->new_reading[row] != 0;
    return LC_OK;
}

static lc_status sim_read_magnetometer(void *context, int16_t counts[3])
{
    const lc_bussim_config *config = sim_of(context)->config;
    if (!config->magnetometer) return LC_ERR_ARGUMENT;
    const int16_t *src = &config->magnetometer[3 * sim_row(context)];
    counts[0] = src[0];
    counts[1] = src[1];
    counts[2] = src[2];
    return LC_OK;
}

static lc_i2c_result sim_node_write(void *context, uint8_t address, const uint8_t *data,
                                    size_t length)
{
    lc_bussim_node *node = sim_node(context);
    node->requested = true;
    node->request_time_s = sim_of(context)->now_s;
    node->request_address = address;
    node->request_data = data;
    node->request_length = length;
    return LC_I2C_PENDING;
}

static void sim_set_mode(void *context, lc_i2c_mode mode)
{
    (void)context;
    (void)mode;
}

static uint64_t sim_node_clock(void *context)
{
    return (uint64_t)(sim_of(context)->now_s * 1e6 + 0.5);
}

/* The timer's HAL context is the run itself. */
static lc_i2c_result sim_timer_write(void *context, uint8_t address, const uint8_t *data,
                                     size_t length)
{
    bussim_run *run = (bussim_run *)context;
    run->timer_requested = true;
    run->timer_request_time_s = run->now_s;
    run->timer_request_address = address;
    run->timer_request_data = data;
    run->timer_request_length = length;
    return LC_I2C_PENDING;
}

/* The timer's crystal, rounded up to the microsecond (so that a tick computed
 * from the inverse crystal is never seen as not yet due). */
static uint64_t sim_timer_clock(void *context)
{
    bussim_run *run = (bussim_run *)context;
    const lc_bussim_config *c = run->config;
    double t = run->now_s;
    double local = t * (1.0 + c->drift_ppm * 1e-6);
    if (c->wander_ppm > 0.0) {
        double omega = 2.0 * BUSSIM_PI / c->wander_period_s;
        local += c->wander_ppm * 1e-6 * (1.0 - cos(omega * t)) / omega;
    }
    double us = ceil(local * 1e6);
    return us > 0.0 ? (uint64_t)us : 0;
}

static double sim_tick_time(const bussim_run *run, uint64_t tick)
{
    const lc_bussim_config *c = run->config;
    double local_s = lc_sync_timer_due_us(&run->timer_settings, tick) * 1e-6;
    return lc_bussim_true_time(local_s, c->drift_ppm, c->wander_ppm, c->wander_period_s);
}

/* One master's wire bits: address byte, then data. */
typedef struct bussim_master {
    bool is_timer;
    lc_bussim_node *node;
    uint8_t address_byte;
    const uint8_t *data;
    size_t length;
} bussim_master;

static uint8_t master_byte(const bussim_master *m, size_t index)
{
    return index == 0 ? m->address_byte : m->data[index - 1];
}

/* Position (bit index from the first address bit) at which @p b first differs
 * from @p a, or SIZE_MAX when one is a prefix of the other / they agree. */
static size_t first_difference(const bussim_master *a, const bussim_master *b)
{
    size_t bytes_a = a->length + 1, bytes_b = b->length + 1;
    size_t n = bytes_a < bytes_b ? bytes_a : bytes_b;
    for (size_t i = 0; i < n; i++) {
        uint8_t x = (uint8_t)(master_byte(a, i) ^ master_byte(b, i));
        if (x == 0) continue;
        size_t bit = 0;
        while (!(x & (0x80u >> bit))) bit++;
        return 8 * i + bit;
    }
    return SIZE_MAX;
}

/* True when @p a wins over @p b (wired-AND: a 0 where the other sends 1). */
static bool master_beats(const bussim_master *a, const bussim_master *b)
{
    size_t bit = first_difference(a, b);
    if (bit == SIZE_MAX) return a->length <= b->length;
    uint8_t byte = master_byte(a, bit / 8);
    return (byte & (0x80u >> (bit % 8))) == 0;
}

static void deliver_sync(bussim_run *run, const uint8_t *data, size_t length, double stop_s)
{
    const lc_bussim_config *c = run->config;
    run->now_s = stop_s;
    for (size_t i = 0; i < c->node_count; i++) {
        lc_bussim_node *node = &run->nodes[i];
        lc_status status = lc_node_on_sync(&node->settings, &node->state, &node->hal, data, length);
        (void)status; /* sensor or sync errors are counted in the node's counters */
        if (node->state.phase == LC_NODE_READY && !node->requested)
            node->poll_time_s = stop_s + c->node_read_time_s;
    }
}

lc_status lc_bussim_run(const lc_bussim_config *config, lc_bussim_node *nodes, uint8_t *bridge,
                        size_t bridge_capacity, lc_bussim_transaction *log, size_t log_capacity,
                        lc_bussim_summary *summary)
{
    if (!config || !nodes || (!bridge && bridge_capacity > 0) || !summary) return LC_ERR_ARGUMENT;
    memset(summary, 0, sizeof *summary);
    lc_status status = lc_bussim_validate(config);
    if (status != LC_OK) return status;

    bussim_run run;
    memset(&run, 0, sizeof run);
    run.config = config;
    run.nodes = nodes;
    const size_t n = config->node_count;
    const double never = INFINITY;

    for (size_t i = 0; i < n; i++) {
        lc_bussim_node *node = &nodes[i];
        memset(node, 0, sizeof *node);
        node->settings = lc_node_default_settings(config->node_ids[i]);
        node->settings.version = config->version;
        node->settings.late_policy = config->late_policy;
        node->settings.max_write_attempts = config->max_write_attempts;
        node->settings.sync_rate_hz = config->sync_rate_hz;
        node->settings.scales = config->scales;
        node->settings.thesis = config->thesis;
        node->settings.filter = config->filter;
        node->settings.fusion = config->fusion;
        node->settings.declination_rad = config->declination_rad;
        node->run = &run;
        node->index = i;
        node->poll_time_s = never;
        lc_node_hal hal = {node,           sim_init_ok,    sim_init_ok,  sim_read_accelerometer,
                           sim_read_gyroscope, sim_read_compass, sim_node_write, sim_set_mode,
                           sim_node_clock, sim_read_magnetometer};
        node->hal = hal;
        status = lc_node_init(&node->settings, &node->state, &node->hal);
        if (status != LC_OK) return status;
    }
    run.timer_settings.address = config->timer_address;
    run.timer_settings.rate_hz = config->sync_rate_hz;
    run.timer_settings.first_sequence = config->first_sequence;
    lc_node_hal timer_hal = {&run, NULL, NULL, NULL, NULL, NULL, sim_timer_write, sim_set_mode,
                             sim_timer_clock, NULL};
    run.timer_hal = timer_hal;
    status = lc_sync_timer_init(&run.timer_settings, &run.timer, &run.timer_hal);
    if (status != LC_OK) return status;

    const lc_i2c_timing *timing = &config->timing;
    const double t_byte = lc_i2c_byte_time(timing);
    const uint64_t samples = config->sample_count;
    const double end_of_periods = sim_tick_time(&run, samples);
    bool boundary_done = samples == 0;
    run.timer_poll_time_s = samples > 0 ? sim_tick_time(&run, 0) : never;
    double bus_free_s = 0.0;
    size_t bridge_used = 0;
    uint64_t syncs = 0;
    bussim_master contenders[LC_NODE_ID_MAX + 2];

    for (;;) {
        /* The next thing to happen: a poll, the timer's tick, the end of the
         * last period, or a START on the free bus. Polls and ticks at the
         * START's instant come first, so that they contend in it. */
        double request_min = run.timer_requested ? run.timer_request_time_s : never;
        double poll_min = never;
        size_t poll_index = SIZE_MAX;
        for (size_t i = 0; i < n; i++) {
            if (nodes[i].requested && nodes[i].request_time_s < request_min)
                request_min = nodes[i].request_time_s;
            if (nodes[i].poll_time_s < poll_min) {
                poll_min = nodes[i].poll_time_s;
                poll_index = i;
            }
        }
        double start_s = request_min < never ? fmax(request_min, bus_free_s) : never;
        double timer_s = run.timer.phase == LC_SYNC_TIMER_IDLE && run.timer.tick < samples
                             ? run.timer_poll_time_s
                             : never;
        double boundary_s = !boundary_done && run.timer.tick >= samples ? end_of_periods : never;

        if (boundary_s < never && boundary_s <= start_s && boundary_s <= poll_min &&
            boundary_s <= timer_s) {
            run.now_s = boundary_s;
            for (size_t i = 0; i < n; i++) {
                status = lc_node_period_boundary(&nodes[i].settings, &nodes[i].state, &nodes[i].hal);
                if (status != LC_OK) return status;
                if (nodes[i].state.phase != LC_NODE_READY) nodes[i].poll_time_s = never;
            }
            boundary_done = true;
            continue;
        }
        if (timer_s < never && timer_s <= start_s && timer_s <= poll_min) {
            run.now_s = timer_s;
            status = lc_sync_timer_poll(&run.timer_settings, &run.timer, &run.timer_hal);
            if (status != LC_OK) return status;
            if (run.timer.phase == LC_SYNC_TIMER_IDLE) /* not yet due by its clock */
                run.timer_poll_time_s = sim_tick_time(&run, run.timer.tick);
            continue;
        }
        if (poll_min < never && poll_min <= start_s) {
            lc_bussim_node *node = &nodes[poll_index];
            run.now_s = poll_min;
            node->poll_time_s = never;
            status = lc_node_poll(&node->settings, &node->state, &node->hal);
            if (status != LC_OK) return status;
            continue;
        }
        if (start_s == never) break;

        /* START: every master whose request is in by now contends. */
        size_t count = 0;
        if (run.timer_requested && run.timer_request_time_s <= start_s) {
            bussim_master m = {true, NULL, (uint8_t)(run.timer_request_address << 1),
                               run.timer_request_data, run.timer_request_length};
            contenders[count++] = m;
        }
        for (size_t i = 0; i < n; i++) {
            if (!nodes[i].requested || nodes[i].request_time_s > start_s) continue;
            bussim_master m = {false, &nodes[i], (uint8_t)(nodes[i].request_address << 1),
                               nodes[i].request_data, nodes[i].request_length};
            contenders[count++] = m;
        }
        size_t winner = 0;
        for (size_t i = 1; i < count; i++)
            if (master_beats(&contenders[i], &contenders[winner])) winner = i;
        const bussim_master *w = &contenders[winner];
        bool is_sync = w->address_byte == LC_BRIDGE_GENERAL_CALL_ADDRESS_BYTE;
        bool acknowledged = is_sync ? n > 0 : (config->bridge_acknowledges &&
                                               w->address_byte == LC_BRIDGE_ONBODY_ADDRESS_BYTE);
        double duration = lc_i2c_transaction_time(timing, acknowledged ? w->length : 0);
        double stop_s = start_s + duration - timing->t_buf;
        double free_s = start_s + duration;
        if (is_sync && acknowledged) syncs++;

        summary->transactions++;
        summary->busy_s += duration;
        if (log && summary->log_entries < log_capacity) {
            lc_bussim_transaction *entry = &log[summary->log_entries++];
            entry->start_s = start_s;
            entry->stop_s = stop_s;
            entry->free_s = free_s;
            entry->sample = syncs;
            entry->address_byte = w->address_byte;
            entry->length = (uint8_t)w->length;
            entry->id = is_sync ? config->timer_address : (w->length > 0 ? w->data[0] : 0);
            entry->contenders = (uint8_t)count;
            entry->acknowledged = acknowledged ? 1 : 0;
        }
        if (is_sync) {
            double tick_s = sim_tick_time(&run, run.timer.tick);
            if (start_s - tick_s > summary->max_sync_delay_s) summary->max_sync_delay_s = start_s - tick_s;
        }

        /* Losers learn of it at their first differing bit and retry when the bus is free. */
        for (size_t i = 0; i < count; i++) {
            if (i == winner) continue;
            const bussim_master *m = &contenders[i];
            size_t bit = first_difference(w, m);
            double lost_s = start_s;
            if (bit != SIZE_MAX)
                lost_s += timing->t_su_addr + (double)(bit / 8) * (t_byte + timing->t_byte_buf) +
                          (double)(bit % 8 + 1) * t_byte / 9.0;
            run.now_s = lost_s;
            summary->arbitration_losses++;
            if (m->is_timer) {
                run.timer_requested = false;
                status = lc_sync_timer_on_write_complete(&run.timer_settings, &run.timer,
                                                         &run.timer_hal, LC_I2C_ARBITRATION_LOST);
                run.timer_poll_time_s = free_s;
            } else {
                m->node->requested = false;
                status = lc_node_on_write_complete(&m->node->settings, &m->node->state,
                                                   &m->node->hal, LC_I2C_ARBITRATION_LOST);
                if (m->node->state.phase == LC_NODE_READY) m->node->poll_time_s = free_s;
            }
            if (status != LC_OK) return status;
        }

        /* The winner's transaction completes at its STOP; the bridge forwards it. */
        run.now_s = stop_s;
        if (acknowledged) {
            lc_bus_transaction transaction;
            memset(&transaction, 0, sizeof transaction);
            transaction.address_byte = w->address_byte;
            transaction.length = (uint8_t)w->length;
            memcpy(transaction.data, w->data, w->length);
            size_t written = 0;
            status = lc_bridge_encode(&transaction, bridge ? bridge + bridge_used : NULL,
                                      bridge_capacity - bridge_used, &written);
            if (status != LC_OK) {
                summary->bridge_bytes = bridge_used;
                return LC_ERR_LENGTH;
            }
            bridge_used += written;
        }
        lc_i2c_result result = acknowledged ? LC_I2C_DONE : LC_I2C_NACK;
        if (w->is_timer) {
            run.timer_requested = false;
            status = lc_sync_timer_on_write_complete(&run.timer_settings, &run.timer,
                                                     &run.timer_hal, result);
            if (status != LC_OK) return status;
            if (run.timer.phase == LC_SYNC_TIMER_IDLE)
                run.timer_poll_time_s = acknowledged ? sim_tick_time(&run, run.timer.tick) : free_s;
            if (acknowledged) {
                run.sample = (size_t)(syncs - 1);
                deliver_sync(&run, w->data, w->length, stop_s);
            }
        } else {
            lc_bussim_node *node = w->node;
            node->requested = false;
            uint64_t sent_before = node->state.counters.sent;
            status = lc_node_on_write_complete(&node->settings, &node->state, &node->hal, result);
            if (status != LC_OK) return status;
            if (node->state.counters.sent > sent_before) summary->packets++;
            if (node->state.phase == LC_NODE_READY) node->poll_time_s = free_s;
        }
        bus_free_s = free_s;
    }

    summary->syncs_sent = syncs;
    summary->ticks_skipped = run.timer.ticks_skipped;
    summary->end_s = fmax(end_of_periods, bus_free_s);
    summary->utilisation = summary->end_s > 0.0 ? summary->busy_s / summary->end_s : 0.0;
    uint64_t latency_us = 0;
    for (size_t i = 0; i < n; i++)
        if (nodes[i].state.counters.max_latency_us > latency_us)
            latency_us = nodes[i].state.counters.max_latency_us;
    summary->max_latency_s = (double)latency_us * 1e-6;
    summary->bridge_bytes = bridge_used;
    return LC_OK;
}
