/* Instruction-count driver (valgrind --tool=callgrind --toggle-collect=measured_*): a
 * filter holding m = M - 1 landmarks, then one typical step (a prediction and the joint
 * updates of 8 observed landmarks, two batches at update_batch = 4) and one first-sighting
 * decision (features, the network, and the new landmark's initialisation). */
#include <stdio.h>

#include "lmsel.h"

static lmsel_state state;
static int32_t ids[LMSEL_N_IDS];
static lmsel_scalar ranges[LMSEL_N_IDS], bearings[LMSEL_N_IDS];
static volatile lmsel_status sink;

#define OBSERVED (LMSEL_CAPACITY - 1 < 8 ? LMSEL_CAPACITY - 1 : 8)

static void landmark(int32_t i, lmsel_scalar *range, lmsel_scalar *bearing)
{
    /* a deterministic spread around the start: 3 to 10 m, all around */
    *range = (lmsel_scalar)3 + (lmsel_scalar)(i % 8);
    *bearing = (lmsel_scalar)(-3) + (lmsel_scalar)6 * (lmsel_scalar)i / (lmsel_scalar)LMSEL_CAPACITY;
}

__attribute__((noinline)) void measured_step(void)
{
    sink = lmsel_predict(&state, (lmsel_scalar)1, (lmsel_scalar)0.1f, LMSEL_DT);
    sink = lmsel_update(&state, OBSERVED, ids, ranges, bearings);
}

__attribute__((noinline)) void measured_decision(void)
{
    lmsel_scalar u[LMSEL_FEATURE_COUNT];
    int32_t accept = 0;
    lmsel_scalar range, bearing;
    landmark(LMSEL_CAPACITY - 1, &range, &bearing);
    sink = lmsel_features(&state, range, bearing, u);
    sink = lmsel_select(u, &accept);
    sink = lmsel_add_landmark(&state, LMSEL_CAPACITY - 1, range, bearing);
}

int main(void)
{
    int32_t i;
    lmsel_init(&state);
    for (i = 0; i < LMSEL_CAPACITY - 1; ++i) {
        lmsel_scalar r, b;
        landmark(i, &r, &b);
        if (lmsel_add_landmark(&state, i, r, b) != LMSEL_OK) {
            return 1;
        }
    }
    for (i = 0; i < OBSERVED; ++i) {
        ids[i] = i;
        landmark(i, &ranges[i], &bearings[i]);
    }
    measured_step();
    measured_decision();
    printf("m = %d landmarks, %d observed: status %d\n", LMSEL_CAPACITY - 1, OBSERVED, (int)sink);
    return sink == LMSEL_OK ? 0 : 1;
}
