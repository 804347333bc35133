/* strvec.h — a growable, NULL-terminated argv (git's strvec): push copies,
 * pushf formats; an allocation failure is remembered and reported once by
 * strvec_ok, so a builder needs no check after every push. */
#ifndef TS_STRVEC_H
#define TS_STRVEC_H

#include <stddef.h>

typedef struct {
    char **v;  /* v[n] == NULL once anything was pushed */
    size_t n, cap;
    int failed; /* an allocation failed: v holds what was pushed before it */
} strvec;

void strvec_push(strvec *sv, const char *s);
void strvec_pushf(strvec *sv, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
int strvec_ok(const strvec *sv);
void strvec_clear(strvec *sv);

#endif
