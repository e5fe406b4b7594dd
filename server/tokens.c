/* The tokens file of INTERFACES.md and constant-time token lookup. */
#include <ctype.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "srv.h"

/* A tokens file beyond this is a mistake (a wrong path, a binary file);
 * refusing it keeps a typo from eating memory. */
#define SRV_TOKENS_MAX 4096
#define SRV_TOKENS_LINE_MAX 1024

static int role_of(const char *s)
{
    if (!strcmp(s, "viewer")) return WIRE_ROLE_VIEWER;
    if (!strcmp(s, "operator")) return WIRE_ROLE_OPERATOR;
    if (!strcmp(s, "admin")) return WIRE_ROLE_ADMIN;
    return 0;
}

int srv_tokens_load(const char *path, srv_tokens *out, char *err, size_t errlen)
{
    memset(out, 0, sizeof *out);
    FILE *f = fopen(path, "r");
    if (!f) {
        snprintf(err, errlen, "%s: cannot open: %s", path, strerror(errno));
        return -1;
    }
    srv_token *items = calloc(SRV_TOKENS_MAX, sizeof *items);
    if (!items) { fclose(f); snprintf(err, errlen, "%s: out of memory", path); return -1; }
    char line[SRV_TOKENS_LINE_MAX + 2];
    int n = 0, lineno = 0, rc = 0;
    while (fgets(line, sizeof line, f)) {
        lineno++;
        size_t L = strlen(line);
        if (L > SRV_TOKENS_LINE_MAX && line[L - 1] != '\n') {
            snprintf(err, errlen, "%s:%d: line longer than %d bytes", path, lineno, SRV_TOKENS_LINE_MAX);
            rc = -1;
            break;
        }
        char *hash = strchr(line, '#');
        if (hash) *hash = 0;
        char *save = NULL;
        char *role = strtok_r(line, " \t\r\n", &save);
        if (!role) continue;
        char *tok = strtok_r(NULL, " \t\r\n", &save);
        char *name = strtok_r(NULL, " \t\r\n", &save);
        char *extra = strtok_r(NULL, " \t\r\n", &save);
        int r = role_of(role);
        if (!r) {
            snprintf(err, errlen, "%s:%d: role \"%s\" is not viewer, operator or admin", path, lineno, role);
            rc = -1;
            break;
        }
        if (!tok || strlen(tok) > WIRE_TOKEN_MAX) {
            snprintf(err, errlen, "%s:%d: token missing or longer than %d bytes", path, lineno, WIRE_TOKEN_MAX);
            rc = -1;
            break;
        }
        if (extra || (name && !wire_name_valid(wire_cstr(name)))) {
            snprintf(err, errlen, "%s:%d: expected ROLE TOKEN [NAME] with NAME of [A-Za-z0-9_.-]{1,63}", path, lineno);
            rc = -1;
            break;
        }
        if (n == SRV_TOKENS_MAX) {
            snprintf(err, errlen, "%s:%d: more than %d tokens", path, lineno, SRV_TOKENS_MAX);
            rc = -1;
            break;
        }
        items[n].role = r;
        items[n].len = strlen(tok);
        memcpy(items[n].token, tok, items[n].len);
        snprintf(items[n].name, sizeof items[n].name, "%s", name ? name : "");
        n++;
    }
    if (rc == 0 && ferror(f)) {
        snprintf(err, errlen, "%s: read error", path);
        rc = -1;
    }
    fclose(f);
    if (rc < 0) { free(items); return rc; }
    out->n = n;
    out->items = items;
    return 0;
}

void srv_tokens_free(srv_tokens *t)
{
    if (!t) return;
    free(t->items);
    t->items = NULL;
    t->n = 0;
}

/* Every entry is compared over the full WIRE_TOKEN_MAX bytes with no early
 * exit and the result selected by masks, so the time taken says nothing
 * about which entry, or which prefix of one, matched. */
int srv_tokens_lookup(const srv_tokens *t, const uint8_t *tok, size_t len, char *name, size_t namelen)
{
    uint8_t given[WIRE_TOKEN_MAX + 1] = { 0 };
    if (name && namelen) name[0] = 0;
    if (len > WIRE_TOKEN_MAX) return 0;
    memcpy(given, tok, len);
    int role = 0, which = -1;
    for (int i = 0; i < t->n; i++) {
        const srv_token *e = &t->items[i];
        unsigned diff = (unsigned)(e->len ^ len);
        for (size_t k = 0; k < WIRE_TOKEN_MAX; k++) diff |= (unsigned)(e->token[k] ^ given[k]);
        /* mask is all ones when diff == 0 */
        unsigned mask = (unsigned)-(int)(((diff | (0u - diff)) >> (sizeof(unsigned) * 8 - 1)) ^ 1u);
        role |= (int)(mask & (unsigned)e->role) & (role == 0 ? ~0 : 0);
        which = (int)((mask & (unsigned)i) | (~mask & (unsigned)which));
    }
    if (role && name && namelen && which >= 0) snprintf(name, namelen, "%s", t->items[which].name);
    return role;
}
