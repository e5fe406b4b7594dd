/* The net layer (net.h): log, clock, addresses and port files. */
#include <arpa/inet.h>
#include <limits.h>
#include <netinet/in.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>

#include "net.h"

uint64_t srv_now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

void srv_log(const char *fmt, ...)
{
    char line[1200];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(line, sizeof line, fmt, ap);
    va_end(ap);
    /* One write per line so lines of concurrent writers never interleave. */
    fprintf(stderr, "blushd: %s\n", line);
}

/* HOST:PORT with HOST an IPv4 address, [IPv6], or "localhost". */
int srv_parse_hostport(const char *s, struct sockaddr_storage *ss, int *loopback)
{
    char host[256];
    const char *colon = strrchr(s, ':');
    if (!colon || colon == s) return SRV_EUSAGE;
    size_t hl = (size_t)(colon - s);
    if (hl >= sizeof host) return SRV_EUSAGE;
    memcpy(host, s, hl);
    host[hl] = 0;
    char *end;
    long port = strtol(colon + 1, &end, 10);
    if (*end || colon[1] == 0 || port < 0 || port > 65535) return SRV_EUSAGE;
    memset(ss, 0, sizeof *ss);
    if (!strcmp(host, "localhost")) snprintf(host, sizeof host, "127.0.0.1");
    if (host[0] == '[') {
        size_t L = strlen(host);
        if (L < 3 || host[L - 1] != ']') return SRV_EUSAGE;
        host[L - 1] = 0;
        struct sockaddr_in6 *a = (struct sockaddr_in6 *)ss;
        if (uv_ip6_addr(host + 1, (int)port, a) != 0) return SRV_EUSAGE;
        *loopback = IN6_IS_ADDR_LOOPBACK(&a->sin6_addr);
        return 0;
    }
    struct sockaddr_in *a = (struct sockaddr_in *)ss;
    if (uv_ip4_addr(host, (int)port, a) != 0) return SRV_EUSAGE;
    if (inet_pton(AF_INET, host, &a->sin_addr) != 1) return SRV_EUSAGE;
    *loopback = (ntohl(a->sin_addr.s_addr) >> 24) == 127;
    return 0;
}

int srv_bound_port(const uv_tcp_t *t)
{
    struct sockaddr_storage ss;
    int len = sizeof ss;
    if (uv_tcp_getsockname(t, (struct sockaddr *)&ss, &len) != 0) return 0;
    return ntohs(ss.ss_family == AF_INET6 ? ((struct sockaddr_in6 *)&ss)->sin6_port
                                          : ((struct sockaddr_in *)&ss)->sin_port);
}

int srv_write_port_file(const char *path, int port, char *err, size_t errlen)
{
    char tmp[4200];
    snprintf(tmp, sizeof tmp, "%s.tmp", path);
    FILE *f = fopen(tmp, "w");
    /* A reader polling for the file never sees it half-written. */
    int ok = f && fprintf(f, "%d\n", port) >= 0;
    if (f && fclose(f) != 0) ok = 0;
    if (!ok || rename(tmp, path) != 0) {
        snprintf(err, errlen, "%s: cannot write the port", path);
        return SRV_EFAIL;
    }
    return 0;
}

int srv__array_grow(void *arrp, int *cap, size_t elem, int first)
{
    if (*cap > INT_MAX / 2) return -1;
    int nc = *cap ? 2 * *cap : first;
    if (elem && (size_t)nc > SIZE_MAX / elem) return -1;
    /* arrp points at a T * variable: read and write it as bytes, so no T *
     * is ever accessed through a void * lvalue. */
    void *old;
    memcpy(&old, arrp, sizeof old);
    void *na = realloc(old, elem * (size_t)nc);
    if (!na) return -1;
    memcpy(arrp, &na, sizeof na);
    *cap = nc;
    return 0;
}
