/*
 * Data-collecting Tier 1 node: initialise, then wait for sync pulses and
 * answer each with one packet (node.h). LOOMCAP_NODE_ID,
 * LOOMCAP_NODE_VERSION (1, 2 or 3) and LOOMCAP_NODE_FILTER (v2: 0 thesis
 * method, 1 fusion filter) may be set at build time.
 */
#include "board.h"
#include "loomcap/node.h"

#ifndef LOOMCAP_NODE_ID
#define LOOMCAP_NODE_ID 0x21
#endif
#ifndef LOOMCAP_NODE_VERSION
#define LOOMCAP_NODE_VERSION 2
#endif
#ifndef LOOMCAP_NODE_FILTER
#define LOOMCAP_NODE_FILTER 1
#endif

static lc_node_state node_state;

int main(void)
{
    board_init();
    const lc_node_hal *hal = board_hal();
    lc_node_settings settings = lc_node_default_settings(LOOMCAP_NODE_ID);
    settings.version = LOOMCAP_NODE_VERSION == 3   ? LC_NODE_PACKET_V3
                       : LOOMCAP_NODE_VERSION == 2 ? LC_NODE_PACKET_V2
                                                   : LC_NODE_PACKET_V1;
    settings.filter = LOOMCAP_NODE_FILTER == 1 ? LC_NODE_FILTER_FUSION : LC_NODE_FILTER_THESIS;
    if (lc_node_init(&settings, &node_state, hal) != LC_OK) return 1;
    for (;;) {
        uint8_t data[LC_SYNC_MESSAGE_SIZE];
        size_t length = 0;
        if (board_take_general_call(data, sizeof data, &length)) {
            /* A general call that is not a sync, or a failed sensor read, is
             * counted in node_state.counters; the node waits for the next pulse. */
            lc_status status = lc_node_on_sync(&settings, &node_state, hal, data, length);
            (void)status;
        }
        if (lc_node_poll(&settings, &node_state, hal) != LC_OK) return 1;
        if (node_state.phase == LC_NODE_SLAVE_WAITING) board_wait_for_interrupt();
    }
}
