/* server/net.h: the growable array and HOST:PORT parsing. */
#include <limits.h>
#include <netinet/in.h>
#include <sys/socket.h>

#include "net.h"
#include "test.h"

static void test_array_grows_and_keeps(void)
{
    int *a = NULL, n = 0, cap = 0;
    for (int i = 0; i < 100; i++) {
        ASSERT_EQ_INT(SRV_ARRAY_RESERVE(a, n, cap, 4), 0);
        ASSERT_LT(n, cap);
        a[n++] = i * 7;
    }
    /* 4, 8, 16, 32, 64, 128: doubling from `first`. */
    ASSERT_EQ_INT(cap, 128);
    for (int i = 0; i < 100; i++) ASSERT_EQ_INT(a[i], i * 7);
    /* Room left: no growth, the same memory. */
    int *before = a;
    ASSERT_EQ_INT(SRV_ARRAY_RESERVE(a, n, cap, 4), 0);
    ASSERT(a == before);
    free(a);
}

static void test_array_refuses_overflow(void)
{
    char *a = NULL;
    int cap = INT_MAX / 2 + 1, n = cap;
    ASSERT_EQ_INT(SRV_ARRAY_RESERVE(a, n, cap, 4), -1);
    ASSERT(a == NULL);
    ASSERT_EQ_INT(cap, INT_MAX / 2 + 1);
}

static void test_hostport(void)
{
    struct sockaddr_storage ss;
    int lo = -1;
    ASSERT_EQ_INT(srv_parse_hostport("127.0.0.1:7421", &ss, &lo), 0);
    ASSERT_EQ_INT(lo, 1);
    ASSERT_EQ_INT(ntohs(((struct sockaddr_in *)&ss)->sin_port), 7421);
    ASSERT_EQ_INT(srv_parse_hostport("0.0.0.0:0", &ss, &lo), 0);
    ASSERT_EQ_INT(lo, 0);
    ASSERT_EQ_INT(srv_parse_hostport("[::1]:80", &ss, &lo), 0);
    ASSERT_EQ_INT(lo, 1);
    ASSERT_EQ_INT(ss.ss_family, AF_INET6);
    ASSERT_EQ_INT(srv_parse_hostport("localhost:1", &ss, &lo), 0);
    ASSERT_EQ_INT(lo, 1);
    ASSERT_EQ_INT(srv_parse_hostport("127.0.0.1:65536", &ss, &lo), SRV_EUSAGE);
    ASSERT_EQ_INT(srv_parse_hostport("127.0.0.1:", &ss, &lo), SRV_EUSAGE);
    ASSERT_EQ_INT(srv_parse_hostport("example.com:80", &ss, &lo), SRV_EUSAGE);
    ASSERT_EQ_INT(srv_parse_hostport("7421", &ss, &lo), SRV_EUSAGE);
}

static const test_case cases[] = {
    TEST(test_array_grows_and_keeps),
    TEST(test_array_refuses_overflow),
    TEST(test_hostport),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
