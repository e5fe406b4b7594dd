/* The tokens file of INTERFACES.md and constant-time token lookup. */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tokens.h"
#include "srv_limits.h"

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

/* One line, with its length (it may hold NUL bytes, which are refused). */
static int parse_line(const char *path, int lineno, char *line, size_t L, srv_token *items, int *n, char *err,
                      size_t errlen)
{
    if (L && line[L - 1] == '\r') L--; /* CRLF files */
    for (size_t i = 0; i < L; i++) {
        unsigned char ch = (unsigned char)line[i];
        /* A NUL would silently end the token early (so "ab\0secret" made
         * "ab" a valid token); any other control byte is as surely a
         * mistake. Only the tab separates fields. */
        if ((ch < 0x20 && ch != '\t') || ch == 0x7f) {
            snprintf(err, errlen, "%s:%d: control byte 0x%02x at column %zu", path, lineno, ch, i + 1);
            return SRV_EFAIL;
        }
    }
    line[L] = 0;
    char *hash = strchr(line, '#');
    if (hash) *hash = 0;
    char *save = NULL;
    char *role = strtok_r(line, " \t", &save);
    if (!role) return 0;
    char *tok = strtok_r(NULL, " \t", &save);
    char *name = strtok_r(NULL, " \t", &save);
    char *extra = strtok_r(NULL, " \t", &save);
    int r = role_of(role);
    if (!r) {
        snprintf(err, errlen, "%s:%d: role \"%s\" is not viewer, operator or admin", path, lineno, role);
        return SRV_EFAIL;
    }
    if (!tok || strlen(tok) > WIRE_TOKEN_MAX || strlen(tok) < SRV_TOKEN_MIN_LEN) {
        snprintf(err, errlen, "%s:%d: token missing, shorter than %d or longer than %d bytes", path, lineno,
                 SRV_TOKEN_MIN_LEN, WIRE_TOKEN_MAX);
        return SRV_EFAIL;
    }
    if (extra || (name && !wire_name_valid(wire_cstr(name)))) {
        snprintf(err, errlen, "%s:%d: expected ROLE TOKEN [NAME] with NAME of [A-Za-z0-9_.-]{1,63}", path, lineno);
        return SRV_EFAIL;
    }
    if (*n == SRV_TOKENS_MAX) {
        snprintf(err, errlen, "%s:%d: more than %d tokens", path, lineno, SRV_TOKENS_MAX);
        return SRV_EFAIL;
    }
    srv_token *t = &items[*n];
    t->role = r;
    t->len = strlen(tok);
    memcpy(t->token, tok, t->len);
    snprintf(t->name, sizeof t->name, "%s", name ? name : "");
    (*n)++;
    return 0;
}

int srv_tokens_load(const char *path, srv_tokens *out, char *err, size_t errlen)
{
    memset(out, 0, sizeof *out);
    FILE *f = fopen(path, "rb");
    if (!f) {
        snprintf(err, errlen, "%s: cannot open: %s", path, strerror(errno));
        return SRV_EFAIL;
    }
    srv_token *items = calloc(SRV_TOKENS_MAX, sizeof *items);
    char *line = malloc(SRV_TOKENS_LINE_MAX + 2);
    if (!items || !line) {
        free(items);
        free(line);
        fclose(f);
        snprintf(err, errlen, "%s: out of memory", path);
        return SRV_EFAIL;
    }
    /* Byte by byte into a bounded line buffer: lengths are counted, never
     * found with strlen, so a NUL cannot hide the rest of a line. */
    int n = 0, lineno = 1, rc = 0, ch;
    size_t L = 0;
    while (rc == 0 && (ch = getc(f)) != EOF) {
        if (ch == '\n') {
            rc = parse_line(path, lineno, line, L, items, &n, err, errlen);
            lineno++;
            L = 0;
            continue;
        }
        if (L == SRV_TOKENS_LINE_MAX) {
            snprintf(err, errlen, "%s:%d: line longer than %d bytes", path, lineno, SRV_TOKENS_LINE_MAX);
            rc = SRV_EFAIL;
            break;
        }
        line[L++] = (char)ch;
    }
    if (rc == 0 && L > 0) rc = parse_line(path, lineno, line, L, items, &n, err, errlen);
    if (rc == 0 && ferror(f)) {
        snprintf(err, errlen, "%s: read error", path);
        rc = SRV_EFAIL;
    }
    fclose(f);
    free(line);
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
