/* Placeholder so the tree links while `blush synth` is being written. */
#include "cli.h"

int cli_synth_main(int argc, char **argv)
{
    (void)argc; (void)argv;
    cli_error("synth: not built yet");
    return CLI_FAIL;
}
