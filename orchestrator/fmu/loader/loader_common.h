/* What the FMI 2.0 and FMI 3.0 loaders share: find libpython, load pythonfmu's own binary, release it at exit.
 *
 * flexcosim's build compiles fmi2_loader.c or fmi3_loader.c into the FMU as binaries/<platform>/<model>.so
 * and renames the binary that pythonfmu (or pythonfmu3) ships to <model>_pythonfmu.so beside it. That binary
 * leaves every Python C-API symbol undefined, so it loads only into a process whose global symbol scope
 * already has libpython (PythonFMU issues #202 and #206). Before it is loaded, the loader makes sure of that:
 *
 *  1. libpython is already loaded: its symbols are global (a Python host such as fmpy), or it was loaded
 *     with RTLD_LOCAL (it is then reopened with RTLD_NOLOAD | RTLD_GLOBAL);
 *  2. otherwise the first of these that dlopen(RTLD_NOW | RTLD_GLOBAL) loads and that exports
 *     Py_IsInitialized: $FLEXCOSIM_LIBPYTHON; the shared library of the interpreter that built the FMU
 *     (FC_RECORDED_LIBPYTHON); the names FC_LIBPYTHON_NAMES (the build's Python version first, then
 *     the other versions, newest first) through the dynamic linker's search path; the same names in
 *     $CONDA_PREFIX/lib and the usual directories (FC_DIRS).
 *
 * A candidate counts only where its standard library is found, and the interpreter is told that home
 * (Py_SetPythonHome, before pythonfmu's binary starts it): else it would search for its home through the
 * `python3` on PATH (or take $PYTHONHOME), and in a host started with a minimal PATH take another
 * installation's standard library of the same version (ModuleNotFoundError: No module named 'math'). The
 * home is $FLEXCOSIM_PYTHONHOME if set; the build's (FC_RECORDED_HOME) for the build's own libpython; else
 * the nearest folder above the library that holds lib/python3.X/os.py (or lib64/...), as an installation
 * lays them out. A libpython the host loaded but has not started is given its home the same way.
 *
 * If none loads, fmi2Instantiate / fmi3Instantiate* return NULL after logging what was tried.
 *
 * pythonfmu's binary is loaded with RTLD_LOCAL, once per copy of the loader (one per unpacked FMU). Right
 * after it, the loader registers an atexit handler that calls the binary's finalizePythonInterpreter():
 * pythonfmu's C++ statics would otherwise be destroyed first and its ELF destructor would then write into
 * the freed block (README, "An abort at exit"). Handlers run in reverse order of registration, so the copy
 * whose instance started the interpreter (in a C host, the first one instantiated) releases it last. The
 * loader is linked with -z nodelete, so that a dlclose cannot run that handler early.
 *
 * The configuration header is written by orchestrator/fmu/build.py; this file is standard C with glibc's
 * dlfcn.h and link.h, and needs no FMI header.
 */
#ifndef FLEXCOSIM_LOADER_COMMON_H
#define FLEXCOSIM_LOADER_COMMON_H

#ifndef _GNU_SOURCE
#define _GNU_SOURCE
#endif
#include <ctype.h>
#include <dlfcn.h>
#include <link.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "flexcosim_loader_config.h"

/* Bind the oldest versions of the dl* functions, so that a loader built against glibc 2.34 or later (where
 * they moved into libc with the version GLIBC_2.34) still loads on older systems, as pythonfmu's binary does. */
#if defined(__x86_64__) && defined(__GLIBC__)
__asm__(".symver dlopen,dlopen@GLIBC_2.2.5");
__asm__(".symver dlsym,dlsym@GLIBC_2.2.5");
__asm__(".symver dlerror,dlerror@GLIBC_2.2.5");
__asm__(".symver dladdr,dladdr@GLIBC_2.2.5");
__asm__(".symver dlclose,dlclose@GLIBC_2.2.5");
__asm__(".symver dl_iterate_phdr,dl_iterate_phdr@GLIBC_2.2.5");
#endif

#define FC_EXPORT __attribute__((visibility("default")))
#define FC_MAYBE_UNUSED __attribute__((unused))
#define FC_ERROR_SIZE 8192

#ifndef FC_RECORDED_LIBPYTHON
#define FC_RECORDED_LIBPYTHON
#endif

#ifndef FC_RECORDED_HOME
#define FC_RECORDED_HOME ""
#endif

static const char *const fc_recorded[] = {FC_RECORDED_LIBPYTHON NULL};
static const char *const fc_names[] = {FC_LIBPYTHON_NAMES NULL};
static const char *const fc_dirs[] = {"/usr/local/lib", "/usr/local/lib64", "/usr/lib/x86_64-linux-gnu", "/usr/lib64",
                                      "/usr/lib", NULL};

static pthread_mutex_t fc_mutex = PTHREAD_MUTEX_INITIALIZER;
static void *fc_runtime;       /* pythonfmu's binary, once loaded */
static char fc_python[4200];   /* the libpython this loader loaded or gave its home, "" if neither */
static char fc_home[4200];     /* the home it gave that libpython */
static int fc_python_loaded;   /* fc_python was loaded here, not by the host */
static int fc_python_logged;   /* fc_python was reported to an instance's logger */

static int fc_bind(void *runtime, char *error, size_t size); /* resolves the FMI functions: each loader */

static void fc_append(char *out, size_t size, const char *format, ...) {
    size_t used = strlen(out);
    if (used + 1 >= size) return;
    va_list args;
    va_start(args, format);
    vsnprintf(out + used, size - used, format, args);
    va_end(args);
}

/* dl_iterate_phdr callback: the path of a loaded libpython3.<minor>... (not the stable-ABI stub libpython3.so). */
static int fc_loaded_libpython(struct dl_phdr_info *info, size_t size, void *data) {
    (void)size;
    const char *name = info->dlpi_name ? info->dlpi_name : "";
    const char *base = strrchr(name, '/');
    base = base ? base + 1 : name;
    if (strncmp(base, "libpython3.", 11) == 0 && isdigit((unsigned char)base[11]) && strstr(base, ".so")) {
        snprintf((char *)data, 4096, "%s", name);
        return 1;
    }
    return 0;
}

/* True if the process has libpython's symbols in its global scope, making them global if need be. */
static int fc_python_present(void) {
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized")) return 1;
    char path[4096] = "";
    if (dl_iterate_phdr(fc_loaded_libpython, path) && path[0]) {
        void *again = dlopen(path, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL);
        if (again && dlsym(RTLD_DEFAULT, "Py_IsInitialized")) return 1;
    }
    return 0;
}

/* Whether `home` (prefix[:exec_prefix]) holds the standard library of Python `version` ("3.11"). */
static int fc_has_stdlib(const char *home, const char *version) {
    char path[8400];
    int prefix = (int)strcspn(home, ":");
    for (const char *const *lib = (const char *const[]){"lib", "lib64", NULL}; *lib; lib++) {
        snprintf(path, sizeof path, "%.*s/%s/python%s/os.py", prefix, home, *lib, version);
        if (access(path, F_OK) == 0) return 1;
    }
    return 0;
}

/* The home of the libpython at `path` (see the top of this file) into `home`; 0 with the reason in `why`. */
static int fc_home_of(const char *path, char *home, size_t size, char *why, size_t why_size) {
    char real[4096], version[16] = "";
    if (!realpath(path, real)) snprintf(real, sizeof real, "%s", path);
    const char *base = strrchr(real, '/') ? strrchr(real, '/') + 1 : real;
    if (sscanf(base, "libpython%15[0-9.]", version) == 1)
        for (size_t n = strlen(version); n && version[n - 1] == '.'; n--) version[n - 1] = 0; /* "3.11.so" */
    if (!strchr(version, '.')) snprintf(version, sizeof version, "%s", FC_PYTHON_VERSION);
    const char *chosen = getenv("FLEXCOSIM_PYTHONHOME");
    if (chosen && chosen[0]) {
        snprintf(home, size, "%s", chosen);
        if (fc_has_stdlib(home, version)) return 1;
        snprintf(why, why_size, "$FLEXCOSIM_PYTHONHOME=%s has no lib/python%s/os.py", chosen, version);
        return 0;
    }
    for (const char *const *p = fc_recorded; *p; p++) {
        char recorded[4096];
        if (realpath(*p, recorded) && strcmp(recorded, real) == 0 && fc_has_stdlib(FC_RECORDED_HOME, version)) {
            snprintf(home, size, "%s", FC_RECORDED_HOME);
            return 1;
        }
    }
    char folder[4096];
    snprintf(folder, sizeof folder, "%s", real);
    snprintf(why, why_size, "no standard library found: no lib/python%s/os.py in", version);
    for (int up = 0; up < 3; up++) {
        char *slash = strrchr(folder, '/');
        if (!slash || slash == folder) break;
        *slash = 0;
        if (fc_has_stdlib(folder, version)) {
            snprintf(home, size, "%s", folder);
            return 1;
        }
        fc_append(why, why_size, " %s", folder);
    }
    return 0;
}

/* Tell the interpreter of the libpython at `path` its home, unless it runs already; 0 with `why` if none. */
static int fc_give_home(void *library, const char *path, char *why, size_t why_size) {
    int (*started)(void) = (int (*)(void))dlsym(library, "Py_IsInitialized");
    if (started && started()) return 1;
    if (!fc_home_of(path, fc_home, sizeof fc_home, why, why_size)) return 0;
    wchar_t *(*decode)(const char *, size_t *) = (wchar_t * (*)(const char *, size_t *)) dlsym(library, "Py_DecodeLocale");
    void (*set_home)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(library, "Py_SetPythonHome");
    wchar_t *home = decode ? decode(fc_home, NULL) : NULL; /* kept: Python reads it until it ends */
    if (!home || !set_home) {
        snprintf(why, why_size, "it cannot be told its home %s (no Py_SetPythonHome)", fc_home);
        return 0;
    }
    set_home(home);
    snprintf(fc_python, sizeof fc_python, "%s", path);
    return 1;
}

/* What an instance's logger is told once: which libpython, and its home; 0 if there is nothing (new) to say. */
static int fc_python_note(char *text, size_t size) {
    if (!fc_python[0] || fc_python_logged) return 0;
    fc_python_logged = 1;
    snprintf(text, size, fc_python_loaded ? "Python for this process loaded from %s, home %s"
                                          : "Python for this process (%s, loaded by the host) given its home %s",
             fc_python, fc_home);
    return 1;
}

/* The host's libpython, not started yet (loaded by LD_PRELOAD, say): its home, where one is found. */
static void fc_home_for_present(void) {
    Dl_info where;
    void *symbol = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    char why[FC_ERROR_SIZE / 2];
    if (symbol && dladdr(symbol, &where) && where.dli_fname) fc_give_home(RTLD_DEFAULT, where.dli_fname, why, sizeof why);
}

/* dlopen one candidate globally; on failure, add it (with dlerror() if `detail`) to `tried`. */
static int fc_try(const char *path, int detail, char *tried, size_t size) {
    void *library = dlopen(path, RTLD_NOW | RTLD_GLOBAL);
    if (library && dlsym(library, "Py_IsInitialized")) {
        Dl_info where;
        const char *file = dladdr(dlsym(library, "Py_IsInitialized"), &where) && where.dli_fname ? where.dli_fname : path;
        char why[FC_ERROR_SIZE / 2] = "";
        if (fc_give_home(library, file, why, sizeof why)) return fc_python_loaded = 1;
        fc_append(tried, size, "%s (%s); ", file, why);
        dlclose(library);
        return 0;
    }
    if (library) {
        fc_append(tried, size, "%s (not a libpython: no Py_IsInitialized); ", path);
        dlclose(library);
    } else if (detail) {
        const char *why = dlerror();
        fc_append(tried, size, "%s (%s); ", path, why ? why : "cannot be loaded");
    }
    return 0;
}

static int fc_load_libpython(char *error, size_t size) {
    char tried[FC_ERROR_SIZE] = "";
    const char *chosen = getenv("FLEXCOSIM_LIBPYTHON");
    if (chosen && chosen[0]) {
        if (fc_try(chosen, 1, tried, sizeof tried)) return 1;
    } else {
        fc_append(tried, sizeof tried, "$FLEXCOSIM_LIBPYTHON (not set); ");
    }
    for (const char *const *p = fc_recorded; *p; p++) {
        if (access(*p, F_OK) != 0) {
            fc_append(tried, sizeof tried, "the build's %s (no such file here); ", *p);
        } else if (fc_try(*p, 1, tried, sizeof tried)) {
            return 1;
        }
    }
    for (const char *const *n = fc_names; *n; n++)
        if (fc_try(*n, 0, tried, sizeof tried)) return 1;
    const char *conda = getenv("CONDA_PREFIX");
    char conda_lib[4096] = "", path[8200];
    if (conda && conda[0]) snprintf(conda_lib, sizeof conda_lib, "%s/lib", conda);
    for (int d = conda_lib[0] ? -1 : 0; d < 0 || fc_dirs[d]; d++) {
        for (const char *const *n = fc_names; *n; n++) {
            snprintf(path, sizeof path, "%s/%s", d < 0 ? conda_lib : fc_dirs[d], *n);
            if (access(path, F_OK) == 0 && fc_try(path, 1, tried, sizeof tried)) return 1;
        }
    }
    fc_append(tried, sizeof tried, "the names");
    for (const char *const *n = fc_names; *n; n++) fc_append(tried, sizeof tried, " %s", *n);
    fc_append(tried, sizeof tried, " through the dynamic linker's search path (LD_LIBRARY_PATH, /etc/ld.so.cache, "
                                   "/lib, /usr/lib), in %s%s", conda_lib, conda_lib[0] ? ", " : "");
    for (int d = 0; fc_dirs[d]; d++) fc_append(tried, sizeof tried, "%s%s", fc_dirs[d], fc_dirs[d + 1] ? ", " : "");
    fc_append(tried, sizeof tried, ": not found");
    snprintf(error, size,
             "cannot load a Python shared library (libpython3.x.so): this FMU runs Python code through %s and the "
             "host process has no Python loaded. Tried: %s. Install Python %s's shared library (Debian, Ubuntu: "
             "apt install libpython%s; any Python 3.10 or newer works), or set FLEXCOSIM_LIBPYTHON to the path of "
             "a libpython3.x.so, and FLEXCOSIM_PYTHONHOME to its installation (the folder that holds "
             "lib/python3.x/os.py) if it is not the folder above the library's.",
             FC_RUNTIME, tried, FC_PYTHON_VERSION, FC_PYTHON_VERSION);
    return 0;
}

/* finalizePythonInterpreter() of pythonfmu's binary, if it is loaded (see the top of this file). */
static void fc_release(void) {
    void *runtime = fc_runtime;
    if (!runtime) return;
    void (*release)(void) = (void (*)(void))dlsym(runtime, "finalizePythonInterpreter");
    if (release) release();
}

/* Load libpython if need be, then pythonfmu's binary beside this file; 0 with a message in `error` if not. */
static int fc_load(char *error, size_t size) {
    int ok = 0;
    pthread_mutex_lock(&fc_mutex);
    if (fc_runtime) {
        ok = 1;
        goto done;
    }
    if (fc_python_present()) {
        fc_home_for_present();
    } else if (!fc_load_libpython(error, size)) {
        goto done;
    }
    Dl_info self;
    if (!dladdr((void *)fc_load, &self) || !self.dli_fname) {
        snprintf(error, size, "the FMU's loader cannot find its own file (dladdr failed)");
        goto done;
    }
    char path[4200];
    size_t n = strlen(self.dli_fname);
    if (n > 3 && strcmp(self.dli_fname + n - 3, ".so") == 0) n -= 3;
    snprintf(path, sizeof path, "%.*s_pythonfmu.so", (int)n, self.dli_fname);
    void *runtime = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!runtime) {
        const char *why = dlerror();
        snprintf(error, size, "cannot load the FMU's %s binary %s: %s", FC_RUNTIME, path, why ? why : "unknown error");
        goto done;
    }
    if (!fc_bind(runtime, error, size)) goto done; /* the binary stays loaded: pythonfmu's cannot be unloaded */
    fc_runtime = runtime;
    atexit(fc_release);
    ok = 1;
done:
    pthread_mutex_unlock(&fc_mutex);
    return ok;
}

/* A copy of `message` with every '%' doubled (the FMI 2.0 logger takes a printf format; pythonfmu passes the
 * message itself as the format), or NULL if it has none or memory is short. Free it with free(). */
FC_MAYBE_UNUSED static char *fc_escaped(const char *message) {
    if (!message || !strchr(message, '%')) return NULL;
    size_t n = strlen(message), extra = 0;
    for (size_t i = 0; i < n; i++) extra += message[i] == '%';
    char *out = malloc(n + extra + 1);
    if (!out) return NULL;
    char *w = out;
    for (size_t i = 0; i < n; i++) {
        *w++ = message[i];
        if (message[i] == '%') *w++ = '%';
    }
    *w = 0;
    return out;
}

/* Does a host that asked for these categories want a message of this category? (Errors always.) */
static int fc_category_wanted(char **categories, size_t n, const char *category) {
    if (n == 0) return 1;
    for (size_t i = 0; i < n; i++)
        if (category && strcmp(categories[i], category) == 0) return 1;
    return 0;
}

static void fc_free_categories(char ***categories, size_t *n) {
    for (size_t i = 0; i < *n; i++) free((*categories)[i]);
    free(*categories);
    *categories = NULL;
    *n = 0;
}

/* Replace the kept categories by a copy of these (NULL entries skipped). */
static void fc_set_categories(char ***categories, size_t *n, size_t count, const char *const given[]) {
    fc_free_categories(categories, n);
    if (count == 0 || !given) return;
    *categories = calloc(count, sizeof **categories);
    if (!*categories) return;
    for (size_t i = 0; i < count; i++)
        if (given[i] && ((*categories)[*n] = strdup(given[i]))) (*n)++;
}

/* The status a call returns: at least that of the worst message the model logged during it (a fatal
 * message counts as an error: the instance still answers), never better than what the runtime returned. */
static int fc_settled(int returned, int worst_logged) {
    if (worst_logged > 3) worst_logged = worst_logged == 4 ? 3 : 0; /* Fatal -> Error; FMI 2.0's Pending: none */
    return returned >= worst_logged ? returned : worst_logged;
}

#endif
