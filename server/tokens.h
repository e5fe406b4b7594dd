/* tokens.h — the tokens file (tokens.c): ROLE TOKEN [NAME] lines, read at
 * start-up and by the reload job, looked up in constant time on the loop. */
#ifndef BLUSH_SRV_TOKENS_H
#define BLUSH_SRV_TOKENS_H

#include <stddef.h>
#include <stdint.h>

#include "wire.h"

typedef struct srv_token {
    int role;
    uint8_t token[WIRE_TOKEN_MAX + 1];
    size_t len;
    char name[WIRE_NAME_MAX + 1];
} srv_token;

typedef struct srv_tokens {
    int n;
    srv_token *items;
} srv_tokens;

/* Parses a tokens file: `ROLE TOKEN [NAME]` a line, `#` comments. */
int srv_tokens_load(const char *path, srv_tokens *out, char *err, size_t errlen);
void srv_tokens_free(srv_tokens *t);
/* Role of a token compared in constant time against every entry (time does
 * not depend on which entry, or how much of one, matched), or 0. name gets
 * the entry's NAME ("" when none). */
int srv_tokens_lookup(const srv_tokens *t, const uint8_t *tok, size_t len, char *name, size_t namelen);

#endif
