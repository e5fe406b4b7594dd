/* net.h — the bottom layer of blushd: the log, the clock, HOST:PORT
 * addresses, port files and the one growable array (net.c). Any thread may log and read the clock;
 * the rest is for the loop thread and start-up. */
#ifndef BLUSH_SRV_NET_H
#define BLUSH_SRV_NET_H

#include <stddef.h>
#include <stdint.h>
#include <uv.h>

/* The server's one error enum. A function of server/ that can fail
 * returns 0 or one of these; one that takes (err, errlen) also puts a
 * message there naming the file, option or value. A parser without that
 * pair (srv_parse_hostport, srv_limits_set) leaves the wording to its
 * caller, which knows which option it was reading; connection writes say
 * only 0 or SRV_EFAIL (the connection is closing). srv_run's code is
 * blushd's exit status: SRV_EUSAGE 2, SRV_EFAIL 1. */
enum {
    SRV_EFAIL = -1,     /* at run time: out of memory, a file, a socket */
    SRV_EUSAGE = -2,    /* bad configuration: an option, a file's contents */
    SRV_ENOTFOUND = -3, /* no such name (an unknown option) */
};

/* Monotonic clock in nanoseconds: t_state, t_ready and PONG all use it. */
uint64_t srv_now_ns(void);

/* One line to stderr, "blushd: " first; one write per line. */
void srv_log(const char *fmt, ...) __attribute__((format(printf, 1, 2)));

/* HOST:PORT (IPv4, [IPv6], localhost) to an address; *loopback says
 * whether it is one. Returns 0 or SRV_EUSAGE. */
struct sockaddr_storage;
int srv_parse_hostport(const char *s, struct sockaddr_storage *ss, int *loopback);

/* The port a bound TCP handle listens on (0 if unknown). */
int srv_bound_port(const uv_tcp_t *t);

/* Writes "PORT\n" to path atomically (a temporary file and a rename).
 * Returns 0 or SRV_EFAIL with a message. */
int srv_write_port_file(const char *path, int port, char *err, size_t errlen);

/* The server's one growable array: makes room for element n of the array
 * `arr` (a T * lvalue) holding `cap` (an int lvalue) elements, doubling
 * from `first`. Evaluates to 0, or -1 when memory runs out or the size
 * would overflow (the array is then unchanged). Usage:
 *     if (SRV_ARRAY_RESERVE(c->handles, c->nhandles, c->caphandles, 4) < 0) fail;
 *     c->handles[c->nhandles++] = h; */
#define SRV_ARRAY_RESERVE(arr, n, cap, first) \
    ((n) < (cap) ? 0 : srv__array_grow((void *)&(arr), &(cap), sizeof *(arr), (first)))
int srv__array_grow(void *arrp, int *cap, size_t elem, int first);

#endif
