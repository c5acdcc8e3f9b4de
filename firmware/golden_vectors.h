/* Golden episode vectors: the layout shared by lmsel/native/golden.py (which writes
 * golden_vectors.c) and the replay harness. */
#ifndef LMSEL_GOLDEN_VECTORS_H
#define LMSEL_GOLDEN_VECTORS_H

#include <stdint.h>

#include "lmsel_config.h"

#if LMSEL_SCALAR_IS_DOUBLE
typedef uint64_t golden_bits;
#else
typedef uint32_t golden_bits;
#endif

typedef struct {
    int32_t episode, step;      /* step 0 starts an episode: the harness calls lmsel_init */
    int32_t count, obs_start;   /* observations: golden_ids[obs_start .. obs_start + count) */
    int32_t status;             /* the expected lmsel_status */
    golden_bits v, w, x, y, theta;
    int32_t done;
    int32_t n_decisions, decision_start;
    uint64_t mean_hash, cov_hash;  /* FNV-1a 64 of the bytes of state.mean and state.cov */
    int32_t kind;               /* GOLDEN_STEP, or a replay call: _INIT_AT, _PREDICT, _OBSERVE */
    golden_bits args[3];        /* init_at (x, y, theta), predict (v, w, dt), observe's goal */
    int32_t allow;              /* observe: selection allowed */
} golden_step;

#define GOLDEN_STEP 0
#define GOLDEN_INIT_AT 1
#define GOLDEN_PREDICT 2
#define GOLDEN_OBSERVE 3

extern const uint32_t golden_step_count;
extern const golden_step golden_steps[];
extern const int32_t golden_ids[];
extern const golden_bits golden_range_bits[];
extern const golden_bits golden_bearing_bits[];
extern const int16_t golden_decision_ids[];
extern const uint8_t golden_accepted[];

#endif
