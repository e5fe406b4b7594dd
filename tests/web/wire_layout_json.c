/* Prints the C codec's message table (wire_layout_json, wire.h) to stdout,
 * for tests/web/wire_layout.test.mjs, which compares client/web/wire.js's
 * LAYOUT with it (ctest test_wire_js). */
#include <stdio.h>
#include <stdlib.h>

#include "wire.h"

int main(void)
{
    size_t n = wire_layout_json(NULL, 0);
    char *buf = malloc(n + 1);
    if (!buf) {
        fprintf(stderr, "wire_layout_json: out of memory for %zu bytes\n", n + 1);
        return 1;
    }
    wire_layout_json(buf, n + 1);
    int ok = fputs(buf, stdout) >= 0 && fflush(stdout) == 0;
    free(buf);
    if (!ok) perror("wire_layout_json: stdout");
    return ok ? 0 : 1;
}
