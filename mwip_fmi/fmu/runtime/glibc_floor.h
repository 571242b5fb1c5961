/*
 * glibc_floor.h: let the Linux x86-64 libraries (the runtime, and the standalone FMUs' binaries)
 * load on glibc 2.17 (CentOS 7 / manylinux2014) although they are compiled on a newer glibc.
 * Force-included by both builds (gcc -include glibc_floor.h); it includes no system header, so
 * it can come before _GNU_SOURCE.
 *
 * The linker binds every imported function to the newest version the build machine's glibc
 * has (dlopen@GLIBC_2.34, stat@GLIBC_2.33) and the loader then refuses the library on any
 * older glibc.  A `.symver` directive binds a reference to an older version instead, one that
 * glibc still exports (for old binaries) and always will:
 *
 *   dlopen, dlsym, dlerror, dladdr   GLIBC_2.2.5.  Until glibc 2.34 they lived in libdl.so.2;
 *       since 2.34 libc.so.6 has them, with the 2.2.5 versions kept for compatibility.  The
 *       build links -Wl,--no-as-needed -ldl so that libdl.so.2 is a NEEDED library: on an old
 *       glibc that is where the loader finds them (versioned lookups do not check which file
 *       defines a symbol), on a new one libdl.so.2 is an empty stub.
 *   stat                               glibc < 2.33 had no stat symbol: <sys/stat.h> made stat()
 *       an inline call of __xstat(_STAT_VER, path, buf), and __xstat@GLIBC_2.2.5 is still
 *       exported.  pyrt_posix.c calls MWIP_GLIBC_FLOOR_STAT instead of stat when this header
 *       defines it.  _STAT_VER is 1 (_STAT_VER_LINUX) on x86-64; struct stat is the kernel's.
 *   strtol, sscanf (glibc >= 2.38)     with _GNU_SOURCE these headers redirect to the C23
 *       __isoc23_* functions (GLIBC_2.38); bound back to the classic ones, which differ only in
 *       accepting "0b" binary prefixes (never used here).  Unreferenced on older glibc: a
 *       .symver of a symbol the object never uses emits nothing.
 *   exp, log, pow, exp2, log2 (libm)   glibc 2.28 replaced their algorithms (new code, < 0.52 ulp)
 *       and 2.29 added new versions (GLIBC_2.29) of the same code without the old SVID error
 *       handling (matherr, _LIB_VERSION).  The GLIBC_2.2.5 symbols of a glibc >= 2.28 wrap that
 *       same code, so the numbers are the same bit for bit; only how an overflow or domain error
 *       is reported differs (HUGE_VAL / NaN and errno either way in the default _POSIX_ mode).  On
 *       glibc 2.17 .. 2.27 the older, correctly rounded algorithms run: rarely a last-bit difference.
 *
 * Everything else either imports is GLIBC_2.2.5 .. 2.15 anyway (memcpy@2.14,
 * posix_spawnp@2.15, __isoc99_sscanf@2.7, __*_chk@2.3.4+ with _FORTIFY_SOURCE; sin, cos,
 * log1p, atan2 ... @GLIBC_2.2.5).  The build
 * checks the result (elf_versions.py: the highest version in .gnu.version_r <= GLIBC_2.17).
 * On aarch64 (the standalone FMUs' aarch64-linux binaries) glibc starts at 2.17, so only the
 * libm functions need binding: exp & co. to GLIBC_2.17, the same code for the same reason.
 * Other architectures get nothing from this header.
 */
#ifndef MWIP_GLIBC_FLOOR_H
#define MWIP_GLIBC_FLOOR_H
#if defined(__linux__) && defined(__x86_64__)

__asm__(".symver dlopen,dlopen@GLIBC_2.2.5");
__asm__(".symver dlsym,dlsym@GLIBC_2.2.5");
__asm__(".symver dlerror,dlerror@GLIBC_2.2.5");
__asm__(".symver dladdr,dladdr@GLIBC_2.2.5");

__asm__(".symver __isoc23_strtol,strtol@GLIBC_2.2.5");
__asm__(".symver __isoc23_strtoul,strtoul@GLIBC_2.2.5");
__asm__(".symver __isoc23_sscanf,__isoc99_sscanf@GLIBC_2.7");

/* the rwlock and once functions of the fork safety (pyrt_fmi.c) moved from libpthread.so.0 to
 * libc.so.6 in glibc 2.34 too; libpthread.so.0 is NEEDED, as libdl.so.2 (see above) */
__asm__(".symver pthread_once,pthread_once@GLIBC_2.2.5");
__asm__(".symver pthread_rwlock_init,pthread_rwlock_init@GLIBC_2.2.5");
__asm__(".symver pthread_rwlock_rdlock,pthread_rwlock_rdlock@GLIBC_2.2.5");
__asm__(".symver pthread_rwlock_wrlock,pthread_rwlock_wrlock@GLIBC_2.2.5");
__asm__(".symver pthread_rwlock_unlock,pthread_rwlock_unlock@GLIBC_2.2.5");
__asm__(".symver pthread_rwlockattr_init,pthread_rwlockattr_init@GLIBC_2.2.5");
__asm__(".symver pthread_rwlockattr_destroy,pthread_rwlockattr_destroy@GLIBC_2.2.5");
__asm__(".symver pthread_rwlockattr_setkind_np,pthread_rwlockattr_setkind_np@GLIBC_2.2.5");

struct stat;
extern int __xstat(int ver, const char *path, struct stat *buf);
__asm__(".symver __xstat,__xstat@GLIBC_2.2.5");
#define MWIP_GLIBC_FLOOR_STAT(path, buf) __xstat(1 /* _STAT_VER_LINUX */, (path), (buf))

__asm__(".symver exp,exp@GLIBC_2.2.5");
__asm__(".symver log,log@GLIBC_2.2.5");
__asm__(".symver pow,pow@GLIBC_2.2.5");
__asm__(".symver exp2,exp2@GLIBC_2.2.5");
__asm__(".symver log2,log2@GLIBC_2.2.5");

#elif defined(__linux__) && defined(__aarch64__)

__asm__(".symver exp,exp@GLIBC_2.17");
__asm__(".symver log,log@GLIBC_2.17");
__asm__(".symver pow,pow@GLIBC_2.17");
__asm__(".symver exp2,exp2@GLIBC_2.17");
__asm__(".symver log2,log2@GLIBC_2.17");

#endif
#endif
