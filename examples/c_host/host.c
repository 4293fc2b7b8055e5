/* A minimal FMI 2.0 co-simulation host in C: FlexJointPlant + SatPbc, gauss-seidel at a fixed step.
 *
 * Build:  gcc -O2 -o host host.c -ldl
 * Run:    ./host PLANT_DIR CONTROLLER_DIR STEPS STEP
 * where PLANT_DIR and CONTROLLER_DIR are the unzipped FlexJointPlant.fmu and SatPbc.fmu.
 * It prints the time and the four angles after every 100 steps, and the final row.
 *
 * It is a plain FMI host: it knows nothing of Python. The FMUs run Python code, and their binary (a loader
 * in front of pythonfmu's) loads libpython into the process itself when the host has none, and releases
 * pythonfmu's runtime at exit (README, "A C host on Linux"). Messages of status discard and worse go to
 * stderr, each with the name of its instance. */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Boolean;
typedef int fmi2Status;
typedef struct {
    void (*logger)(void *, const char *, fmi2Status, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} fmi2CallbackFunctions;

typedef struct {
    void *lib;
    fmi2Component c;
    char xml[1 << 17];
    fmi2Component (*instantiate)(const char *, int, const char *, const char *, const fmi2CallbackFunctions *,
                                 fmi2Boolean, fmi2Boolean);
    fmi2Status (*setup)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
    fmi2Status (*enter_init)(fmi2Component);
    fmi2Status (*exit_init)(fmi2Component);
    fmi2Status (*set_real)(fmi2Component, const fmi2ValueReference *, size_t, const fmi2Real *);
    fmi2Status (*get_real)(fmi2Component, const fmi2ValueReference *, size_t, fmi2Real *);
    fmi2Status (*do_step)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
    fmi2Status (*terminate)(fmi2Component);
    void (*free_instance)(fmi2Component);
} Fmu;

/* The FMI 2.0 logger: `message` is a printf format for the arguments that follow. */
static void logger(void *env, const char *name, fmi2Status status, const char *category, const char *message, ...) {
    if (status <= 1) return;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s] status %d: ", name, status);
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

static void die(const char *what, const char *detail) {
    fprintf(stderr, "host: %s: %s\n", what, detail);
    exit(1);
}

static void *symbol(Fmu *f, const char *name) {
    void *p = dlsym(f->lib, name);
    if (!p) die("missing FMI function", name);
    return p;
}

/* The attribute `attr` of the element that carries name="`name`" (or the root, for name NULL). */
static void attribute(const Fmu *f, const char *name, const char *attr, char *out, size_t size) {
    char key[128];
    const char *at = f->xml;
    if (name) {
        snprintf(key, sizeof key, "name=\"%s\"", name);
        if (!(at = strstr(f->xml, key))) die("no variable", name);
        while (at > f->xml && *at != '<') at--;
    }
    snprintf(key, sizeof key, " %s=\"", attr);
    const char *v = strstr(at, key);
    if (!v) die("no attribute", attr);
    v += strlen(key);
    size_t n = strcspn(v, "\"");
    if (n >= size) n = size - 1;
    memcpy(out, v, n);
    out[n] = 0;
}

static fmi2ValueReference vr(const Fmu *f, const char *name) {
    char text[32];
    attribute(f, name, "valueReference", text, sizeof text);
    return (fmi2ValueReference)strtoul(text, NULL, 10);
}

static void load(Fmu *f, const char *dir, const char *instance) {
    char path[4096], id[256], guid[128], uri[4200];
    snprintf(path, sizeof path, "%s/modelDescription.xml", dir);
    FILE *md = fopen(path, "r");
    if (!md) die("cannot open", path);
    f->xml[fread(f->xml, 1, sizeof f->xml - 1, md)] = 0;
    fclose(md);
    attribute(f, NULL, "guid", guid, sizeof guid);
    const char *cs = strstr(f->xml, "<CoSimulation");
    if (!cs) die("not a co-simulation FMU", dir);
    const char *mid = strstr(cs, "modelIdentifier=\"") + strlen("modelIdentifier=\"");
    snprintf(id, sizeof id, "%.*s", (int)strcspn(mid, "\""), mid);
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    if (!(f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL))) die("dlopen", dlerror());
    f->instantiate = symbol(f, "fmi2Instantiate");
    f->setup = symbol(f, "fmi2SetupExperiment");
    f->enter_init = symbol(f, "fmi2EnterInitializationMode");
    f->exit_init = symbol(f, "fmi2ExitInitializationMode");
    f->set_real = symbol(f, "fmi2SetReal");
    f->get_real = symbol(f, "fmi2GetReal");
    f->do_step = symbol(f, "fmi2DoStep");
    f->terminate = symbol(f, "fmi2Terminate");
    f->free_instance = symbol(f, "fmi2FreeInstance");
    static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    if (!(f->c = f->instantiate(instance, 1 /* fmi2CoSimulation */, guid, uri, &callbacks, 0, 0)))
        die("fmi2Instantiate failed", dir);
    if (f->setup(f->c, 0, 0.0, 0.0, 0, 0.0) || f->enter_init(f->c) || f->exit_init(f->c))
        die("initialisation failed", dir);
}

int main(int argc, char **argv) {
    if (argc != 5) die("usage", "host PLANT_DIR CONTROLLER_DIR STEPS STEP");
    static Fmu plant, ctrl;
    load(&plant, argv[1], "plant");
    load(&ctrl, argv[2], "controller");
    long steps = strtol(argv[3], NULL, 10);
    double h = strtod(argv[4], NULL);
    const char *q_names[4] = {"q_l1", "q_l2", "q_m1", "q_m2"}, *u_names[2] = {"i_m1", "i_m2"};
    fmi2ValueReference q_plant[4], q_ctrl[4], u_ctrl[2], u_plant[2];
    for (int i = 0; i < 4; i++) q_plant[i] = vr(&plant, q_names[i]), q_ctrl[i] = vr(&ctrl, q_names[i]);
    for (int i = 0; i < 2; i++) u_ctrl[i] = vr(&ctrl, u_names[i]), u_plant[i] = vr(&plant, u_names[i]);
    fmi2Real q[4], u[2];
    for (long k = 0; k <= steps; k++) {
        double t = k * h; /* from the integer index: no drift */
        plant.get_real(plant.c, q_plant, 4, q);     /* 1. sample q(t_k) */
        ctrl.set_real(ctrl.c, q_ctrl, 4, q);       /* 2. set it on the controller */
        ctrl.get_real(ctrl.c, u_ctrl, 2, u);        /* 3. u_k, direct feedthrough */
        plant.set_real(plant.c, u_plant, 2, u);     /* 4. hold u_k over the step */
        if (k % 100 == 0 || k == steps) printf("%.17g %.17g %.17g %.17g %.17g\n", t, q[0], q[1], q[2], q[3]);
        if (k == steps) break;
        if (plant.do_step(plant.c, t, h, 1) || ctrl.do_step(ctrl.c, t, h, 1)) die("fmi2DoStep failed", "");
    }
    plant.terminate(plant.c);
    ctrl.terminate(ctrl.c);
    plant.free_instance(plant.c);
    ctrl.free_instance(ctrl.c);
    return 0;
}
