/* How fast this machine streams memory: each of T threads (1 or 2) sums its own 256 MB
 * buffer three times with AVX-512 loads (AVX2 where built without AVX-512); prints GB/s
 * over all threads. The bound of the batch-one inference step (docs/model.md) is its
 * weight bytes over this figure.
 *   gcc -O2 -march=native -pthread bench/bandwidth.c -o target/bandwidth && target/bandwidth 2 */
#include <immintrin.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define N (64L * 1024 * 1024) /* floats per thread: 256 MB */
#define PASSES 3

static float *buf[2];
static float sums[2];

static void *run(void *arg) {
    long t = (long)arg;
#ifdef __AVX512F__
    __m512 acc = _mm512_setzero_ps();
    for (int pass = 0; pass < PASSES; pass++)
        for (long i = 0; i < N; i += 16) acc = _mm512_add_ps(acc, _mm512_loadu_ps(buf[t] + i));
    sums[t] = _mm512_reduce_add_ps(acc); /* keeps the loads from being optimised away */
#else
    __m256 acc = _mm256_setzero_ps(), acc2 = _mm256_setzero_ps();
    for (int pass = 0; pass < PASSES; pass++)
        for (long i = 0; i < N; i += 16) {
            acc = _mm256_add_ps(acc, _mm256_loadu_ps(buf[t] + i));
            acc2 = _mm256_add_ps(acc2, _mm256_loadu_ps(buf[t] + i + 8));
        }
    float lanes[8];
    _mm256_storeu_ps(lanes, _mm256_add_ps(acc, acc2));
    sums[t] = lanes[0] + lanes[1] + lanes[2] + lanes[3] + lanes[4] + lanes[5] + lanes[6] + lanes[7];
#endif
    return 0;
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

int main(int argc, char **argv) {
    int threads = argc > 1 ? atoi(argv[1]) : 2;
    if (threads < 1 || threads > 2) {
        fprintf(stderr, "usage: %s 1|2\n", argv[0]);
        return 2;
    }
    for (int t = 0; t < threads; t++) {
        buf[t] = aligned_alloc(64, N * sizeof(float));
        if (!buf[t]) {
            fprintf(stderr, "out of memory\n");
            return 1;
        }
        for (long i = 0; i < N; i++) buf[t][i] = 1.0f;
    }
    pthread_t tid[2];
    double began = now();
    for (long t = 0; t < threads; t++) pthread_create(&tid[t], 0, run, (void *)t);
    for (int t = 0; t < threads; t++) pthread_join(tid[t], 0);
    double seconds = now() - began;
    printf("%d thread(s): %.1f GB/s (checksum %g)\n", threads,
           threads * PASSES * N * sizeof(float) / seconds / 1e9, sums[0]);
    return 0;
}
