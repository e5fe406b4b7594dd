#include "cli.h"
int cli_bench_capture_main(int argc, char **argv)
{
    (void)argc;
    (void)argv;
    return CLI_USAGE;
}
