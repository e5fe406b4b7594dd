/* server.h — the server layer: listeners, accept, signals, reload, start
 * and stop (server.c), and what --metrics says and whom it lets in
 * (metrics.c; its connections are the web layer's). main.c needs only
 * srv_run (and srv_config from srv_limits.h, SRV_EUSAGE from net.h). */
#ifndef BLUSH_SRV_SERVER_H
#define BLUSH_SRV_SERVER_H

#include <stddef.h>

#include "session.h"
#include "srv_limits.h"
#include "streams.h"

/* Loads subjects, listens and serves until SIGTERM/SIGINT. Returns 0 after
 * a clean shutdown, or SRV_EUSAGE / SRV_EFAIL. */
int srv_run(const srv_config *cfg, char *err, size_t errlen);

/* metrics.c */
int srv_metrics_start(srv_server *srv, const char *hostport, char *err, size_t errlen);
void srv_metrics_close(srv_server *srv);

#endif
