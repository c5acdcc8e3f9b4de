/*
 * What one cold memory access costs on this machine, to compare with the k-NN query's time
 * (README, Benchmarks, the k-NN C): a chase through the pages of a region in random order,
 * each visit's address read from the page before it (so the visits cannot overlap), reading
 * LINES cache lines of each page on the way.
 *
 *     cc -O2 benchmarks/page_chase.c -o /tmp/page_chase
 *     for mb in 1 4 16; do for lines in 1 16; do for huge in 0 1; do
 *         /tmp/page_chase $mb $lines $huge; done; done; done
 *
 * HUGE 1 asks for transparent huge pages (madvise), 0 forbids them.
 */
#define _DEFAULT_SOURCE
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

#define PAGE 4096
#define LINE 64

static double seconds(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(int argc, char **argv)
{
    size_t bytes, pages, i, p, step, steps = 2000000;
    int lines, huge, line;
    size_t *order;
    char *region;
    uint64_t sink = 0;
    double start;
    if (argc != 4) {
        fprintf(stderr, "usage: page_chase MEGABYTES LINES HUGE\n");
        return 2;
    }
    bytes = (size_t)atol(argv[1]) << 20;
    lines = atoi(argv[2]);
    huge = atoi(argv[3]);
    pages = bytes / PAGE;
    if (pages < 2 || lines < 1 || lines > PAGE / LINE
        || posix_memalign((void **)&region, (size_t)2 << 20, bytes) != 0) {
        fprintf(stderr, "page_chase: bad arguments or no memory\n");
        return 2;
    }
    madvise(region, bytes, huge ? MADV_HUGEPAGE : MADV_NOHUGEPAGE);
    memset(region, 0, bytes);
    order = (size_t *)malloc(pages * sizeof *order);
    if (order == NULL) {
        return 2;
    }
    for (i = 0; i < pages; ++i) {
        order[i] = i;
    }
    srand(1);
    for (i = pages - 1; i > 0; --i) { /* Fisher-Yates: one cycle through every page */
        size_t j = ((size_t)rand() * ((size_t)RAND_MAX + 1) + (size_t)rand()) % (i + 1);
        size_t t = order[i];
        order[i] = order[j];
        order[j] = t;
    }
    for (i = 0; i < pages; ++i) {
        *(size_t *)(region + order[i] * PAGE) = order[(i + 1) % pages] * PAGE;
    }
    p = order[0] * PAGE;
    start = seconds();
    for (step = 0; step < steps; ++step) {
        for (line = 1; line < lines; ++line) {
            sink += *(uint64_t *)(region + p + (size_t)LINE * (size_t)line + 8);
        }
        p = *(size_t *)(region + p);
    }
    printf("%zu MiB, %d lines per page, huge pages %s: %.1f ns per page visit (%llu)\n",
           bytes >> 20, lines, huge ? "asked" : "off",
           (seconds() - start) / (double)steps * 1e9, (unsigned long long)(sink & 1));
    return 0;
}
