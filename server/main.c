/* blushd: serves the appearance rig over the wire protocol (PROTOCOL.md). */
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "server.h"

static void usage(FILE *f)
{
    fprintf(f,
            "usage: blushd --subjects DIR [--listen HOST:PORT|unix:PATH] [--tokens FILE]\n"
            "              [--metrics HOST:PORT] [--name NAME] [--port-file FILE]\n"
            "              [--http HOST:PORT] [--web-root DIR] [--bus URLS [--bus-name STAGE]] [limits...]\n"
            "\n"
            "Serves every subject file DIR/NAME.exr over the Blush wire protocol v1.\n"
            "  --subjects DIR      folder of subject files (reloaded on SIGHUP)\n"
            "  --listen ADDR       where to listen (127.0.0.1:%d); port 0 picks one\n"
            "  --tokens FILE       lines of ROLE TOKEN [NAME], ROLE viewer|operator|admin;\n"
            "                      without it only loopback is allowed and any token is an operator\n"
            "  --metrics ADDR      Prometheus text on http://ADDR/metrics, liveness on /healthz\n"
            "  --name NAME         server name sent in WELCOME (blushd)\n"
            "  --port-file FILE    write the TCP port bound to FILE (for port 0)\n"
            "  --metrics-port-file FILE  likewise for --metrics\n"
            "  --http ADDR         the web viewer on http://ADDR/ and WebSocket v1 on ws://ADDR/ws\n"
            "                      (same tokens, roles and limits as --listen)\n"
            "  --http-port-file FILE     write the port bound by --http to FILE\n"
            "  --render-assets on|off    prepare the face for the page's own WebGL2 renderer\n"
            "                      (default on; off: pages show server frames, and --http starts\n"
            "                      at once instead of after preparing the mesh)\n"
            "  --web-root DIR      the web client's files (default: <data>/web of an installed\n"
            "                      tree, else %s/client/web; docs/FILES.md \"Data files\")\n"
            "  --livelink ADDR     receive Live Link Face (ARKit curves) on UDP ADDR, e.g. 0.0.0.0:11111\n"
            "  --livelink-rig [NAME=]SUBJECT/INSTANCE  the shared instance those curves drive (kept open);\n"
            "                      repeatable: NAME= picks packets by their subject name, the one\n"
            "                      without NAME takes every other name\n"
            "  --livelink-allow LIST  sources allowed: loopback (default), any, ADDR[/BITS], comma-separated\n"
            "  --livelink-port-file FILE  write the UDP port bound by --livelink to FILE\n"
            "  --curve-map FILE    Live Link curves remapped: CSV curve,gain,offset,min,max (reread on SIGHUP)\n"
            "  --curve-filter none|ema:T|oneeuro:MINCUT,BETA  Live Link curves smoothed (T ms; One Euro: Hz, s);\n"
            "                      one rig's own: --livelink-rig ...SUBJECT/INSTANCE@FILTER\n"
            "  --emotion-map FILE  curve -> emotion table, CSV emotion,au,curve,weight\n"
            "                      (default: the built-in one, data/emotion_map.csv)\n"
            "  --emotion-tau-ms N  smoothing time constant of curve-derived emotions (50)\n"
            "  --bus URLS          share instances with other replicas over NATS JetStream,\n"
            "                      nats://HOST:PORT[,nats://HOST:PORT...] (default: $BLUSHD_BUS if set)\n"
            "  --bus-name STAGE    the stage: its buckets are blush_STAGE and blush_STAGE_presence\n"
            "                      (default: $BLUSHD_BUS_NAME, else blush)\n"
            "  --bus-grace S       an instance no replica holds ends after S seconds (30)\n"
            "  --bus-replicas N    JetStream replicas of the buckets, 1 to 5 (1; 3 on a 3-node cluster)\n"
            "  --help, --version\n"
            "\nLimits (default in parentheses):\n",
            WIRE_DEFAULT_PORT, BLUSH_SOURCE_DIR);
    char lim[8192];
    if (srv_limits_help(lim, sizeof lim) >= sizeof lim) abort(); /* the table outgrew this buffer */
    fputs(lim, f);
    fprintf(f, "\nSignals: SIGHUP reloads subjects (and tokens); SIGTERM/SIGINT shut down cleanly.\n"
               "Exit status: 0 after a clean shutdown, 2 on bad usage, 1 on other failures.\n");
}

int main(int argc, char **argv)
{
    srv_config cfg;
    memset(&cfg, 0, sizeof cfg);
    srv_limits_default(&cfg.limits);
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (!strcmp(a, "--help") || !strcmp(a, "-h")) { usage(stdout); return 0; }
        if (!strcmp(a, "--version")) { printf("blushd %s (protocol %d.%d)\n", BLUSH_VERSION, WIRE_MAJOR, WIRE_MINOR); return 0; }
    }
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (strncmp(a, "--", 2) != 0) {
            fprintf(stderr, "blushd: unexpected argument \"%s\" (see --help)\n", a);
            return 2;
        }
        if (i + 1 >= argc) {
            fprintf(stderr, "blushd: %s needs a value (see --help)\n", a);
            return 2;
        }
        const char *v = argv[++i];
        if (!strcmp(a, "--subjects")) cfg.subjects_dir = v;
        else if (!strcmp(a, "--listen")) cfg.listen = v;
        else if (!strcmp(a, "--tokens")) cfg.tokens_path = v;
        else if (!strcmp(a, "--metrics")) cfg.metrics = v;
        else if (!strcmp(a, "--name")) cfg.name = v;
        else if (!strcmp(a, "--port-file")) cfg.port_file = v;
        else if (!strcmp(a, "--metrics-port-file")) cfg.metrics_port_file = v;
        else if (!strcmp(a, "--http")) cfg.http = v;
        else if (!strcmp(a, "--render-assets")) {
            if (strcmp(v, "on") && strcmp(v, "off")) {
                fprintf(stderr, "blushd: --render-assets %s: expected on or off\n", v);
                return 2;
            }
            cfg.no_render_assets = !strcmp(v, "off");
        }
        else if (!strcmp(a, "--http-port-file")) cfg.http_port_file = v;
        else if (!strcmp(a, "--web-root")) cfg.web_root = v;
        else if (!strcmp(a, "--livelink")) cfg.livelink = v;
        else if (!strcmp(a, "--livelink-rig")) {
            if (cfg.nlivelink_rig == SRV_LL_RIGS) {
                fprintf(stderr, "blushd: --livelink-rig %s: at most %d rigs\n", v, SRV_LL_RIGS);
                return 2;
            }
            cfg.livelink_rig[cfg.nlivelink_rig++] = v;
        }
        else if (!strcmp(a, "--livelink-allow")) cfg.livelink_allow = v;
        else if (!strcmp(a, "--livelink-port-file")) cfg.livelink_port_file = v;
        else if (!strcmp(a, "--emotion-map")) cfg.emotion_map = v;
        else if (!strcmp(a, "--curve-map")) cfg.curve_map = v;
        else if (!strcmp(a, "--curve-filter")) cfg.curve_filter = v;
        else if (!strcmp(a, "--bus")) cfg.bus = v;
        else if (!strcmp(a, "--bus-name")) cfg.bus_name = v;
        else if (!strcmp(a, "--bus-grace") || !strcmp(a, "--bus-replicas")) {
            char *end;
            long t = strtol(v, &end, 10);
            int grace = !strcmp(a, "--bus-grace");
            if (!*v || *end || t < 1 || t > (grace ? 86400 : 5)) {
                fprintf(stderr, "blushd: %s %s: expected 1 to %s\n", a, v, grace ? "86400 (seconds)" : "5");
                return 2;
            }
            if (grace) cfg.bus_grace_s = (int)t;
            else cfg.bus_replicas = (int)t;
        }
        else if (!strcmp(a, "--emotion-tau-ms")) {
            char *end;
            long t = strtol(v, &end, 10);
            if (!*v || *end || t < 1 || t > 10000) {
                fprintf(stderr, "blushd: --emotion-tau-ms %s: expected 1 to 10000 (milliseconds)\n", v);
                return 2;
            }
            cfg.emotion_tau_ms = (int)t;
        }
        else {
            int rc = srv_limits_set(&cfg.limits, a + 2, v);
            if (rc == SRV_ENOTFOUND) { fprintf(stderr, "blushd: unknown option %s (see --help)\n", a); return 2; }
            if (rc < 0) { fprintf(stderr, "blushd: %s %s: not a whole number in range (see --help)\n", a, v); return 2; }
        }
    }
    if (cfg.limits.render_msaa == 3) {
        fprintf(stderr, "blushd: --render-msaa 3: expected 0 (automatic), 1, 2 or 4 samples\n");
        return 2;
    }
    /* The deploy configurations (blushd.conf, compose, Kubernetes) set the
     * stage by environment; an option on the command line wins. Empty is
     * off, so one conf file serves with and without a bus. */
    const char *ev = getenv("BLUSHD_BUS");
    if (!cfg.bus && ev && *ev) cfg.bus = ev;
    ev = getenv("BLUSHD_BUS_NAME");
    if (!cfg.bus_name && ev && *ev) cfg.bus_name = ev;
    if (!cfg.subjects_dir) {
        fprintf(stderr, "blushd: --subjects DIR is required (see --help)\n");
        return 2;
    }
    /* A peer that vanishes mid-write must give EPIPE, not kill us. */
    signal(SIGPIPE, SIG_IGN);
    char err[1024] = "";
    int rc = srv_run(&cfg, err, sizeof err);
    if (rc == SRV_EUSAGE) { fprintf(stderr, "blushd: %s\n", err); return 2; }
    if (rc < 0) { fprintf(stderr, "blushd: %s\n", err); return 1; }
    return 0;
}
