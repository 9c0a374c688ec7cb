// Force-included (CMakeLists.txt) into every translation unit built by GCC < 13 for a target
// above SSE2. GCC 12's AVX-512 intrinsic headers start vectors from _mm512_undefined_pd(), and
// -Wuninitialized / -Wmaybe-uninitialized then fire inside them wherever Eigen's AVX-512 packet
// code is inlined (GCC bug 105593, fixed in GCC 13): about 1200 warnings per build, and none with
// -Werror. GCC matches a diagnostic to the pragmas in force at its location, so including the
// intrinsics here, inside the push/pop, silences only the warnings located in those headers;
// the same warnings in qtraj's own code are still reported.
#pragma once
#if defined(__GNUC__) && !defined(__clang__) && defined(__cplusplus)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <immintrin.h>
#pragma GCC diagnostic pop
#endif
