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
    uint32_t lk_lost; /* frames or datagrams beyond the buffers (the core sees them as lost) */
    struct fw_can_frame lk_frames[FW_IN_MAX_FRAMES];
    struct fw_dgram lk_dgrams[FW_IN_MAX_DGRAMS];
};

/* Lockstep clock (the way PX4/ArduPilot SITL run against their simulators). Tick 1 starts at once;
 * every later tick n waits, however long it takes in wall time, for the simulator's release frame on
 * FW_LOCKSTEP_COB_ID, which it sends after it advanced the plant by one period on the SYNC of tick
 * n - 1 and sent that period's frames and vision datagrams. Data: the release counter (u32 LE, = n - 1,
 * the SYNCs the simulator has seen), then the number of CAN frames (u8) and datagrams (u8) it sent
 * since the previous release; the tick starts only when all of them have arrived, so the core sees
 * exactly that period's input whatever the kernel's delivery order. Nominal time = tick x period,
 * never an overrun. 0x7FF is reserved in CiA 301 (no service uses it): no device on a real bus
 * sends it, and the firmware refuses lockstep on anything but a virtual CAN interface. */
#define FW_LOCKSTEP_COB_ID 0x7FFu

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

/* Start the periodic clock: the first tick is one wall period from now (lockstep: at once). */
int fw_seam_clock_start(struct fw_seam *s, uint32_t rate_hz, double time_dilation);
/* Sleep until the next tick (clock_nanosleep TIMER_ABSTIME). Missed ticks
 * are skipped, not replayed: *overruns receives their number. *now_ns is the
 * tick's nominal time, *late_us the nominal lateness of the wake-up. */
int fw_seam_clock_wait(struct fw_seam *s, uint64_t *now_ns, uint32_t *overruns, uint32_t *late_us);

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
