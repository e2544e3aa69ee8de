/* The hardware interface a port implements for the IWGP bench core (bench.h).
 *
 * The core calls these and nothing else: no malloc, no OS calls, no stdio. A port is
 *   - a plant: a physical rig (read the encoders, command the motor driver) or a simulation
 *     (port/linux uses the C mirror of the Python plant, plant.h);
 *   - a platform: a monotonic microsecond clock, a CSPRNG, and a way to send a UDP datagram.
 * Every function is called from the context that calls iwip_bench_receive()/iwip_bench_poll();
 * a port that serves ticks from a timer interrupt must serialise the two (see README.md).
 */
#ifndef IWIP_HAL_H
#define IWIP_HAL_H

#include <stddef.h>
#include <stdint.h>

#include "iwip/config.h"

/* An opaque peer address (e.g. IPv4 address + port); compared bytewise. */
#define IWIP_ADDR_MAX 16
typedef struct {
    uint8_t len;
    uint8_t b[IWIP_ADDR_MAX];
} iwip_addr;

typedef struct iwip_hal {
    void *ctx;

    /* ---- plant ---- */
    /* Prepare the plant of a new (pending) session without disturbing the running one; it replaces
     * whatever an earlier, unconfirmed pending session had prepared (one pending slot).
     * cfg: the HELLO's configuration, or NULL for the bench's own; x0: initial state (cfg only).
     * Writes the initial measurement to y0. Returns 1 if cfg was applied, 0 if the bench used its
     * own physics (a real rig always returns 0), -1 if cfg is refused (message in err). A refused
     * configuration -- also one whose initial measurement y0 is not finite -- MUST leave the plant of
     * the pending session as it was (IWGP/3 R22a: a refused HELLO leaves no state): prepare into a
     * scratch plant and keep it only on success. (If a port returns >= 0 with a non-finite y0 anyway,
     * the core refuses the HELLO and ends the pending session, whose plant is then gone.) */
    int (*prepare)(void *ctx, const iwip_plant_config *cfg, const double x0[4], double y0[4], char *err,
                   size_t errlen);
    /* The prepared plant becomes the one actuated (the pending session was confirmed). */
    void (*activate)(void *ctx);
    /* Command the motor: tau [N.m], after the core's clamp. d1, d2: pushes [N.m] (simulation only;
     * a real rig ignores them). Also called with zeros to stop actuating. */
    void (*apply_torque)(void *ctx, double tau, double d1, double d2);
    /* Let h seconds pass with the torque last applied; 0 on success, -1 on failure (the core then
     * latches FAULT, cause INTERNAL). Simulation: integrate the plant over h. Real rig: hold the
     * torque for h (a blocking wait on the control timer), so that one lockstep COMMAND actuates for
     * exactly h; the core sets torque 0 afterwards (R40). NULL: lockstep is not offered (HELLOs for
     * mode 0 get ERROR MODE); real time never calls it with a NULL pointer. */
    int (*advance)(void *ctx, double h);
    /* Read the sensors: theta1, dtheta1, theta2, dtheta2 [rad, rad/s, rad, rad/s]. */
    void (*read_sensors)(void *ctx, double y[4]);

    /* ---- platform ---- */
    /* Monotonic time in microseconds (never goes back; wraps after 584 000 years). */
    uint64_t (*now_us)(void *ctx);
    /* n bytes from a CSPRNG (nonces, session ids, and the 32-byte cookie secret drawn once in
     * iwip_bench_init); 0 on success. */
    int (*random)(void *ctx, uint8_t *buf, size_t n);
    /* Send one datagram to `to` (best effort). */
    void (*send)(void *ctx, const uint8_t *data, size_t n, const iwip_addr *to);
    /* One line of diagnostics (no key material is ever passed); may be NULL. */
    void (*log)(void *ctx, const char *line);
} iwip_hal;

#endif
