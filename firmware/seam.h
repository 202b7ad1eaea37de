/* seam.h - the hardware seam: CAN (SocketCAN raw), clock (absolute periodic ticks with time dilation, or lockstep ticks released by a simulator), vision UDP. */
#ifndef FW_SEAM_H
#define FW_SEAM_H

#include <netinet/in.h>
#include <stdint.h>
#include <time.h>

#include "canopen.h"
#include "core.h"

/* Everything the control core does not see. The serial line of the link
 * thread (link_server_run(), mailbox.h) has its own functions below. */
struct fw_seam {
    int can_fd;
    int udp_fd;
    struct sockaddr_in udp_sender; /* vision_sender_address:port, INADDR_ANY / 0 = any */
    struct timespec next;          /* CLOCK_MONOTONIC wall time of the next tick */
    uint64_t wall_period_ns;       /* nominal period x time dilation */
    uint64_t nominal_period_ns;
    uint64_t tick; /* ticks elapsed (nominal time = tick x nominal period) */
    /* Lockstep (simulation only, fw_seam_lockstep_enable): what arrived before the tick's release,
     * handed to fw_seam_can_recv / fw_seam_udp_recv in arrival order. */
    int lockstep;
    uint32_t lk_nframes, lk_ndgrams;
    uint32_t lk_lost;   /* frames or datagrams beyond the buffers (the core sees them as lost) */
    uint32_t lk_sent;   /* CAN frames sent since the last tick end */
    uint16_t lk_digest; /* fw_seam_lockstep_digest over their ids, in send order */
    uint8_t lk_flags;   /* FW_LOCKSTEP_F_* of the release that started the current tick */
    struct fw_can_frame lk_frames[FW_IN_MAX_FRAMES];
    struct fw_dgram lk_dgrams[FW_IN_MAX_DGRAMS];
};

/* Lockstep clock (the way PX4/ArduPilot SITL run against their simulators). Two frames on ids that
 * CiA 301 reserves (0x780..0x7FF; no service uses 0x7FE or 0x7FF, so no device on a real bus sends
 * them), and the firmware refuses lockstep on anything but a virtual CAN interface:
 *
 *  - tick end, firmware -> simulator, FW_LOCKSTEP_TICK_END_COB_ID, sent when tick n's frames are out
 *    (at the start of the wait for tick n + 1, and on close): the tick n (u32 LE), the number of CAN
 *    frames the firmware sent in it (u16 LE) and fw_seam_lockstep_digest over their ids in send order
 *    (u16 LE). The simulator takes tick n's frames (its SYNC among them) only once the tick end and
 *    all the frames it counts have arrived, in whatever order the kernel delivers them, and checks the
 *    digest against the order in which they came.
 *  - release, simulator -> firmware, FW_LOCKSTEP_COB_ID: sent after the simulator advanced the plant
 *    on tick n's SYNC and sent that period's frames and vision datagrams. Data: the tick n it
 *    completed (u32 LE), the number of CAN frames (u8) and datagrams (u8) it sent since its previous
 *    release, and FW_LOCKSTEP_F_* flags (u8). Tick 1 starts at once; every later tick n + 1 waits,
 *    however long it takes in wall time, for release n and every frame and datagram it announces, so
 *    the core sees exactly that period's input whatever the kernel's delivery order.
 *
 * Order: the frames one thread sends on one socket reach the other sockets in send order only while
 * the thread stays on one CPU (SocketCAN and UDP on loopback queue them on the sending CPU's
 * backlog; after a migration a later frame can overtake an earlier one still queued on the other
 * CPU). The lockstep loop therefore pins itself to its CPU (fw_seam_clock_start), as the simulator
 * does; the digest makes any reordering that still happened loud instead of a different flight.
 * Nominal time = tick x period, never an overrun. */
#define FW_LOCKSTEP_COB_ID          0x7FFu
#define FW_LOCKSTEP_TICK_END_COB_ID 0x7FEu
enum {
    FW_LOCKSTEP_RELEASE_LEN = 7,
    FW_LOCKSTEP_TICK_END_LEN = 8,
    /* The released tick takes a link command: it starts only once the link thread has posted one (the
     * simulator's host sent it while the clock stood), so it takes effect at exactly that tick. */
    FW_LOCKSTEP_F_COMMAND = 1u
};

/* The tick end's digest: d = (d * 31 + id + 1) mod 2^16 over the frames' 11-bit ids, from d = 0. */
uint16_t fw_seam_lockstep_digest(uint16_t d, uint32_t id);
/* 1 if the current tick was released with FW_LOCKSTEP_F_COMMAND (0 off lockstep). */
int fw_seam_lockstep_takes_command(const struct fw_seam *s);

/* Switches the clock to lockstep if ifname is a virtual CAN interface (rtnetlink: type ARPHRD_CAN,
 * link kind "vcan" or "vxcan"); 0, or -1 with the reason on stderr (the firmware must then not run).
 * Call after fw_seam_can_open and fw_seam_udp_open. */
int fw_seam_lockstep_enable(struct fw_seam *s, const char *ifname);

/* Raw CAN socket on ifname: non-blocking, error frames enabled. 0 or -1 (perror'd). */
int fw_seam_can_open(struct fw_seam *s, const char *ifname);
/* Drain up to max received frames without blocking (lockstep: the frames of the released tick).
 * Returns the count, or -1 on a socket error. */
int fw_seam_can_recv(struct fw_seam *s, struct fw_can_frame *out, uint32_t max);
/* Queue n frames without blocking; returns how many the socket refused. */
uint32_t fw_seam_can_send(struct fw_seam *s, const struct fw_can_frame *f, uint32_t n);

enum { FW_SEAM_UDP_DRAIN = 64 }; /* datagrams read per tick at most */

/* UDP socket bound to address:port, non-blocking, taking datagrams only from
 * sender:sender_port ("0.0.0.0" / 0: any). 0 or -1 (perror'd). */
int fw_seam_udp_open(struct fw_seam *s, const char *address, uint32_t port, const char *sender, uint32_t sender_port);
/* Read up to FW_SEAM_UDP_DRAIN queued datagrams, drop those not from the
 * sender, and return the newest max of the rest in arrival order (oversized
 * ones kept with length 0 so that they are rejected and counted). */
int fw_seam_udp_recv(struct fw_seam *s, struct fw_dgram *out, uint32_t max);

/* Start the periodic clock: the first tick is one wall period from now (lockstep: at once, and the
 * calling thread, the loop, is pinned to the CPU it runs on; -1 if that fails). */
int fw_seam_clock_start(struct fw_seam *s, uint32_t rate_hz, double time_dilation);
/* Sleep until the next tick (clock_nanosleep TIMER_ABSTIME). Missed ticks
 * are skipped, not replayed: *overruns receives their number. *now_ns is the
 * tick's nominal time, *late_us the nominal lateness of the wake-up. */
int fw_seam_clock_wait(struct fw_seam *s, uint64_t *now_ns, uint32_t *overruns, uint32_t *late_us);

/* Closes the sockets (lockstep: after the tick end of the frames sent since the last one). */
void fw_seam_close(struct fw_seam *s);

/* ---- serial line of the link thread (firmware/link_server.c) ---- */
/* "DEVICE" or "DEVICE@BAUD" (default 115200): raw 8N1, no flow control, non-blocking.
 * The descriptor, or -1 (the reason on stderr unless quiet). */
int fw_seam_serial_open(const char *spec, int quiet);
/* Waits up to timeout_ms for input and reads at most cap bytes: their count,
 * 0 if none came, FW_SERIAL_HANGUP if the line is gone (the peer hung up or
 * the adapter vanished: POLLHUP/POLLERR, or EOF): close it and reopen. */
enum { FW_SERIAL_HANGUP = -1 };
long fw_seam_serial_read(int fd, uint8_t *buf, size_t cap, int timeout_ms);
/* Writes all len bytes within timeout_ms: 0, or -1 (line gone or stalled). */
int fw_seam_serial_write(int fd, const uint8_t *p, size_t len, int timeout_ms);

#endif /* FW_SEAM_H */
