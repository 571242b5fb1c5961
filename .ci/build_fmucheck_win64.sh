#!/usr/bin/env bash
# build_fmucheck_win64.sh PREFIX: the FMU Compliance Checker (with FMI Library 2.0.3) of
# ../shared/tools/fmi-hosts/fmu-compliance-checker.tar.gz, cross-compiled for Windows with
# mingw-w64, installed as PREFIX/bin/fmuCheck.win64.exe.  `mwip-fmi compat` runs the FMUs' win64
# binaries in it under wine (mwip_fmi/report/importers.py; FMI_HOSTS_WIN64_DIR=PREFIX).
# Idempotent: nothing to do when the binary is there.  About 2 min on 2 cores (C only).
#
# What the cross build changes in a copy of the sources (the tarball is left as it is):
# - the CMake projects (checker, FMI Library, its expat) are C only (`project(... C)`): Debian's
#   mingw-w64 C compiler comes without its C++ compiler, and no C++ file is built;
# - FMI Library's ExternalProject and its expat's get the same toolchain file, and
#   FMUCHK_FMI_PLATFORM=win64 (the platform folder it loads binaries from; it would take the
#   build host's, linux64);
# - <Shlwapi.h> and -lShlwapi, as the sources spell them for Windows' case-blind file system,
#   point at mingw-w64's shlwapi.h and libshlwapi.a; expat is linked statically (XML_STATIC).
# The tarball comes from ../shared/tools/fmi-hosts beside the project (FMI_HOSTS_SRC: elsewhere).
set -euo pipefail
PREFIX=${1:?usage: $0 PREFIX}
HERE=$(cd "$(dirname "$0")" && pwd)
TAR=${FMI_HOSTS_SRC:-$HERE/../../shared/tools/fmi-hosts}/fmu-compliance-checker.tar.gz
EXE=$PREFIX/bin/fmuCheck.win64.exe
[ -x "$EXE" ] && { echo "$EXE"; exit 0; }
[ -f "$TAR" ] || { echo "build_fmucheck_win64.sh: $TAR not found" >&2; exit 1; }
CC=$(command -v x86_64-w64-mingw32-gcc-win32 || command -v x86_64-w64-mingw32-gcc || true)
[ -n "$CC" ] || { echo "build_fmucheck_win64.sh: no mingw-w64 C compiler (apt-get install gcc-mingw-w64-x86-64-win32)" >&2; exit 1; }
CMAKE=/usr/bin/cmake  # Debian's: the checker's CMake files predate CMake 4
[ -x "$CMAKE" ] || CMAKE=$(command -v cmake)
WORK=$(mktemp -d "${TMPDIR:-/tmp}/fmucheck-win64.XXXXXX")
trap 'rm -rf "$WORK"' EXIT
tar -xzf "$TAR" -C "$WORK"
SRC=$WORK/fmu-compliance-checker
sed -i 's/^project (FMIComplianceChecker)/project (FMIComplianceChecker C)/' "$SRC/CMakeLists.txt"
sed -i 's/^project (FMILibrary)/project (FMILibrary C)/' "$SRC/FMIL/CMakeLists.txt"
sed -i 's/^project(expat)/project(expat C)/' "$SRC"/FMIL/ThirdParty/Expat/expat-*/CMakeLists.txt
sed -i "s|^\t-DFMILIB_BUILD_TESTS:BOOLEAN=OFF|\t-DFMILIB_BUILD_TESTS:BOOLEAN=OFF\n\t-DCMAKE_TOOLCHAIN_FILE:PATH=$WORK/mingw.cmake|" \
    "$SRC/CMakeLists.txt"
sed -i "s|^\t\t-DBUILD_tools:BOOLEAN=OFF|\t\t-DBUILD_tools:BOOLEAN=OFF\n\t\t-DCMAKE_TOOLCHAIN_FILE:PATH=$WORK/mingw.cmake|" \
    "$SRC/FMIL/Config.cmake/fmixml.cmake"
grep -q "CMAKE_TOOLCHAIN_FILE:PATH" "$SRC/CMakeLists.txt" && grep -q "CMAKE_TOOLCHAIN_FILE:PATH" "$SRC/FMIL/Config.cmake/fmixml.cmake" || { echo "build_fmucheck_win64.sh: FMIL settings not found" >&2; exit 1; }
ROOT=$(dirname "$(dirname "$CC")")/x86_64-w64-mingw32
INC=$(echo '#include <shlwapi.h>' | "$CC" -E -M - | tr ' \\' '\n\n' | awk '/\/shlwapi\.h$/ && !f { print; f = 1 }')
INC=$(dirname "${INC:-/usr/share/mingw-w64/include/shlwapi.h}")
LIB=$("$CC" -print-file-name=libshlwapi.a)
[ -f "$INC/shlwapi.h" ] && [ -f "$LIB" ] || { echo "build_fmucheck_win64.sh: no shlwapi.h / libshlwapi.a in mingw-w64" >&2; exit 1; }
mkdir -p "$WORK/shim/include" "$WORK/shim/lib"
ln -s "$INC/shlwapi.h" "$WORK/shim/include/Shlwapi.h"
ln -s "$LIB" "$WORK/shim/lib/libShlwapi.a"
cat > "$WORK/mingw.cmake" <<EOF
set(CMAKE_SYSTEM_NAME Windows)
set(CMAKE_SYSTEM_PROCESSOR x86_64)
set(CMAKE_C_COMPILER $CC)
set(CMAKE_RC_COMPILER x86_64-w64-mingw32-windres)
set(CMAKE_FIND_ROOT_PATH $ROOT)
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_C_FLAGS_INIT "-I$WORK/shim/include -DXML_STATIC")
set(CMAKE_EXE_LINKER_FLAGS_INIT "-L$WORK/shim/lib -static-libgcc")
EOF
"$CMAKE" -S "$SRC" -B "$WORK/build" -DCMAKE_TOOLCHAIN_FILE="$WORK/mingw.cmake" -DCMAKE_BUILD_TYPE=Release \
    -DFMUCHK_FMI_PLATFORM=win64 -DFMUCHK_INSTALL_PREFIX="$WORK/install" > "$WORK/configure.log" 2>&1 ||
    { tail -30 "$WORK/configure.log" >&2; exit 1; }
"$CMAKE" --build "$WORK/build" -j "${JOBS:-2}" --target install > "$WORK/build.log" 2>&1 ||
    { tail -30 "$WORK/build.log" >&2; exit 1; }
mkdir -p "$PREFIX/bin"
cp "$WORK/install/fmuCheck.win64.exe" "$EXE.tmp" && mv "$EXE.tmp" "$EXE"
echo "$EXE"
