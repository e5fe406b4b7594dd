/* `blush infer` (placeholder while capture is brought up). */
#include "cli.h"
int cli_infer_main(int argc, char **argv)
{
    (void)argc;
    (void)argv;
    return CLI_USAGE;
}
