/* Standalone replay harness: feeds the golden observations to the exported firmware and
 * compares every output bit for bit, and the state through hashes of its bytes. No Python,
 * no heap; prints through report(), which a bare-metal port replaces.
 * Exit status 0 when every step matches, 1 at the first divergence (named on stdout). */
#include <stdio.h>
#include <string.h>

#include "golden_vectors.h"
#include "lmsel.h"

#ifdef LMSEL_ARM
#include "arm_support.h"
#define REPORT lmsel_arm_report
#else
#define REPORT printf
#endif

static lmsel_state state;
static lmsel_output out;

static uint64_t fnv1a64(const void *data, size_t size)
{
    const unsigned char *bytes = (const unsigned char *)data;
    uint64_t hash = 0xcbf29ce484222325ull;
    size_t i;
    for (i = 0; i < size; ++i) {
        hash = (hash ^ bytes[i]) * 0x100000001b3ull;
    }
    return hash;
}

static lmsel_scalar from_bits(golden_bits bits)
{
    lmsel_scalar value;
    memcpy(&value, &bits, sizeof value);
    return value;
}

static golden_bits to_bits(lmsel_scalar value)
{
    golden_bits bits;
    memcpy(&bits, &value, sizeof bits);
    return bits;
}

static int check_bits(const golden_step *g, const char *field, golden_bits expected, lmsel_scalar got)
{
    if (to_bits(got) == expected) {
        return 1;
    }
    REPORT("FAIL episode %ld step %ld: %s expected 0x%llx got 0x%llx\n", (long)g->episode,
           (long)g->step, field, (unsigned long long)expected, (unsigned long long)to_bits(got));
    return 0;
}

static int check_hash(const golden_step *g, const char *field, uint64_t expected, uint64_t got)
{
    if (expected == got) {
        return 1;
    }
    REPORT("FAIL episode %ld step %ld: %s differs (FNV-1a of its bytes: expected 0x%llx got "
           "0x%llx)\n", (long)g->episode, (long)g->step, field, (unsigned long long)expected,
           (unsigned long long)got);
    return 0;
}

static int check_int(const golden_step *g, const char *field, long expected, long got)
{
    if (expected == got) {
        return 1;
    }
    REPORT("FAIL episode %ld step %ld: %s expected %ld got %ld\n", (long)g->episode,
           (long)g->step, field, expected, got);
    return 0;
}

int main(void)
{
    static int32_t ids[LMSEL_N_IDS];
    static lmsel_scalar ranges[LMSEL_N_IDS];
    static lmsel_scalar bearings[LMSEL_N_IDS];
    uint32_t s;
    int32_t i;
    for (s = 0; s < golden_step_count; ++s) {
        const golden_step *g = &golden_steps[s];
        lmsel_status status;
        int ok = 1;
        for (i = 0; i < g->count && i < LMSEL_N_IDS; ++i) {
            ids[i] = golden_ids[g->obs_start + i];
            ranges[i] = from_bits(golden_range_bits[g->obs_start + i]);
            bearings[i] = from_bits(golden_bearing_bits[g->obs_start + i]);
        }
        if (g->kind == GOLDEN_INIT_AT) {
            status = lmsel_init_at(&state, from_bits(g->args[0]), from_bits(g->args[1]),
                                   from_bits(g->args[2]));
        } else if (g->kind == GOLDEN_PREDICT) {
            status = lmsel_predict(&state, from_bits(g->args[0]), from_bits(g->args[1]),
                                   from_bits(g->args[2]));
        } else if (g->kind == GOLDEN_OBSERVE) {
            lmsel_scalar goal[2];
            goal[0] = from_bits(g->args[0]);
            goal[1] = from_bits(g->args[1]);
            status = lmsel_observe(&state, g->count, ids, ranges, bearings, goal, g->allow, NULL,
                                   NULL, &out);
        } else {
            if (g->step == 0) {
                lmsel_init(&state);
            }
            status = lmsel_step(&state, g->count, ids, ranges, bearings, &out);
        }
        ok = ok && check_int(g, "status", g->status, status);
        if (g->kind == GOLDEN_INIT_AT || g->kind == GOLDEN_PREDICT) {
            ok = ok && check_hash(g, "state.mean", g->mean_hash, fnv1a64(state.mean, sizeof state.mean));
            ok = ok && check_hash(g, "state.cov", g->cov_hash, fnv1a64(state.cov, sizeof state.cov));
            if (!ok) {
                return 1;
            }
            continue;
        }
        ok = ok && check_bits(g, "v", g->v, out.v);
        ok = ok && check_bits(g, "w", g->w, out.w);
        ok = ok && check_bits(g, "x", g->x, out.x);
        ok = ok && check_bits(g, "y", g->y, out.y);
        ok = ok && check_bits(g, "theta", g->theta, out.theta);
        ok = ok && check_int(g, "done", g->done, out.done);
        ok = ok && check_int(g, "decisions", g->n_decisions, out.n_decisions);
        for (i = 0; ok && i < g->n_decisions; ++i) {
            ok = check_int(g, "decision id", golden_decision_ids[g->decision_start + i],
                           out.decision_id[i])
                 && check_int(g, "accepted", golden_accepted[g->decision_start + i],
                              out.accepted[i]);
        }
        ok = ok && check_hash(g, "state.mean", g->mean_hash, fnv1a64(state.mean, sizeof state.mean));
        ok = ok && check_hash(g, "state.cov", g->cov_hash, fnv1a64(state.cov, sizeof state.cov));
        if (!ok) {
            return 1;
        }
    }
    REPORT("OK: %lu steps bit-identical to lmsel's exact engine (%s, M = %d)\n",
           (unsigned long)golden_step_count, LMSEL_SCALAR_IS_DOUBLE ? "double" : "float",
           LMSEL_CAPACITY);
    return 0;
}
