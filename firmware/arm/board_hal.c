/*
 * HAL stub of a generic Cortex-M4F board. The clock is real (DWT cycle
 * counter, extended to 64 bits); the I2C port and the sensors are
 * placeholders to be replaced by the part's drivers: they report a level,
 * motionless node, a compass that never has a new reading, and writes that
 * every slave acknowledges.
 */
#include "board.h"

#define DWT_CTRL (*(volatile uint32_t *)0xE0001000u)
#define DWT_CYCCNT (*(volatile uint32_t *)0xE0001004u)
#define DEMCR (*(volatile uint32_t *)0xE000EDFCu)
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)

typedef struct board_state {
    uint32_t last_cycles;
    uint64_t cycles_high;
    lc_i2c_mode mode;
    volatile bool general_call;
    uint8_t general_call_data[2];
    volatile size_t general_call_length;
} board_state;

static board_state board;

void SysTick_Handler(void);
void I2C_Event_Handler(void);

static uint64_t board_cycles(void)
{
    uint32_t now = DWT_CYCCNT;
    if (now < board.last_cycles) board.cycles_high += (uint64_t)1 << 32;
    board.last_cycles = now;
    return board.cycles_high | now;
}

/* Keeps the 64-bit extension of the cycle counter: at least one read per wrap (67 s at 64 MHz). */
void SysTick_Handler(void)
{
    (void)board_cycles();
}

/* Slave receive of a general call: the part's driver fills in the bytes. */
void I2C_Event_Handler(void)
{
    board.general_call_length = 2;
    board.general_call = true;
}

static lc_status stub_init(void *context)
{
    (void)context;
    return LC_OK;
}

static lc_status stub_accelerometer(void *context, int16_t counts[3])
{
    (void)context;
    counts[0] = 0;
    counts[1] = 0;
    counts[2] = 256; /* +1 g on z: lying level */
    return LC_OK;
}

static lc_status stub_gyroscope(void *context, uint16_t counts[3])
{
    (void)context;
    for (int i = 0; i < 3; i++) counts[i] = 382; /* LPR530AL zero rate, 1.23 V of 3.3 V */
    return LC_OK;
}

static lc_status stub_compass(void *context, lc_compass_reading *reading)
{
    (void)context;
    reading->heading = 0;
    reading->pitch = 0;
    reading->roll = 0;
    reading->is_new = false;
    return LC_OK;
}

static lc_status stub_magnetometer(void *context, int16_t counts[3])
{
    (void)context;
    counts[0] = 200; /* 20 uT north, 45 uT down: a level node facing north */
    counts[1] = 0;
    counts[2] = 450;
    return LC_OK;
}

static lc_i2c_result stub_write(void *context, uint8_t address, const uint8_t *data, size_t length)
{
    (void)context;
    (void)address;
    (void)data;
    (void)length;
    return LC_I2C_DONE;
}

static void stub_mode(void *context, lc_i2c_mode mode)
{
    ((board_state *)context)->mode = mode;
}

static uint64_t board_clock_us(void *context)
{
    (void)context;
    return board_cycles() / (BOARD_CORE_CLOCK_HZ / 1000000u);
}

static const lc_node_hal hal = {&board,         stub_init,      stub_init,  stub_accelerometer,
                                stub_gyroscope, stub_compass,   stub_write, stub_mode,
                                board_clock_us, stub_magnetometer};

const lc_node_hal *board_hal(void) { return &hal; }

void board_init(void)
{
    DEMCR |= 1u << 24; /* TRCENA */
    DWT_CYCCNT = 0;
    DWT_CTRL |= 1u;    /* CYCCNTENA */
    SYST_RVR = BOARD_CORE_CLOCK_HZ / 1000u - 1u; /* 1 kHz */
    SYST_CSR = 7u;     /* core clock, interrupt, enable */
}

bool board_take_general_call(uint8_t *data, size_t capacity, size_t *length)
{
    if (!board.general_call) return false;
    size_t n = board.general_call_length < capacity ? board.general_call_length : capacity;
    for (size_t i = 0; i < n; i++) data[i] = board.general_call_data[i];
    *length = n;
    board.general_call = false;
    return true;
}

void board_wait_for_interrupt(void)
{
    __asm__ volatile("wfi");
}
