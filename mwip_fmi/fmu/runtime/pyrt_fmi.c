/*
 * pyrt_fmi.c: what the FMI 2.0 and FMI 3.0 layers (fmi2.c, fmi3.c) do alike over pyrt:
 * calling a slave method for a status, the value-reference lists of the get/set calls,
 * the debug-logging categories and the FMU states (Python objects owned by an instance).
 * Every function here expects the GIL to be held, except pyrt_set_categories.
 */
#define _GNU_SOURCE
#include <stdlib.h>
#include <string.h>
#ifdef _WIN32
#include <windows.h>
#else
#include <dlfcn.h>
#include <pthread.h>
#include <unistd.h>
#endif

#include "pyrt.h"

#define STATE_MAGIC 0x6d777374u /* "mwst": a pointer that is not one of our states is refused */

/* ---------------------------------------------------------------------------------- */
/* Live instances: a handle is looked up here before it is read, so a call after
 * fmiXFreeInstance (or a second free) is refused without touching freed memory. */

#ifdef _WIN32
static SRWLOCK g_live_lock = SRWLOCK_INIT;
#define LIVE_LOCK() AcquireSRWLockExclusive(&g_live_lock)
#define LIVE_UNLOCK() ReleaseSRWLockExclusive(&g_live_lock)
#else
/* Every FMI call looks its handle up here before it takes the GIL, so a fork() while another
 * thread held this lock left it held in the child, whose first FMI call then blocked for ever.
 * The forking thread holds it across fork(), whoever started Python (a Python host's os.fork
 * too).  A leaf lock: its holders wait for nothing else, so its prepare handler cannot deadlock
 * (registered before the GIL's handlers, at the first lookup, it runs after theirs). */
static pthread_mutex_t g_live_lock = PTHREAD_MUTEX_INITIALIZER;

static void live_fork_prepare(void)
{
    pthread_mutex_lock(&g_live_lock);
}

static void live_fork_after(void)
{
    pthread_mutex_unlock(&g_live_lock);
}

static void live_fork_handlers(void)
{
    pthread_atfork(live_fork_prepare, live_fork_after, live_fork_after);
}

static void live_lock(void)
{
    static pthread_once_t once = PTHREAD_ONCE_INIT;
    pthread_once(&once, live_fork_handlers);
    pthread_mutex_lock(&g_live_lock);
}
#define LIVE_LOCK() live_lock()
#define LIVE_UNLOCK() pthread_mutex_unlock(&g_live_lock)
#endif
static void **g_live;
static size_t g_nlive, g_live_cap;

int pyrt_live_add(void *instance)
{
    int rc = 0;
    LIVE_LOCK();
    if (g_nlive == g_live_cap) {
        size_t cap = g_live_cap ? 2 * g_live_cap : 16;
        void **grown = realloc(g_live, cap * sizeof *grown);
        if (grown) {
            g_live = grown;
            g_live_cap = cap;
        }
    }
    if (g_nlive < g_live_cap)
        g_live[g_nlive++] = instance;
    else
        rc = -1;
    LIVE_UNLOCK();
    return rc;
}

int pyrt_live_has(const void *instance)
{
    size_t i;
    int found = 0;
    LIVE_LOCK();
    for (i = 0; !found && i < g_nlive; i++)
        found = g_live[i] == instance;
    LIVE_UNLOCK();
    return found;
}

int pyrt_live_remove(const void *instance)
{
    size_t i;
    int found = 0;
    LIVE_LOCK();
    for (i = 0; !found && i < g_nlive; i++)
        if (g_live[i] == instance) {
            g_live[i] = g_live[--g_nlive];
            found = 1;
        }
    LIVE_UNLOCK();
    return found;
}

/* ---------------------------------------------------------------------------------- */
/* fork() in a C host while another thread is inside an FMU: the child would inherit a GIL
 * held by a thread that does not exist there and block in its first FMI call.  The prepare
 * handler takes the GIL, so the forking thread holds it across fork(); the child then lets
 * Python forget the other threads (PyOS_AfterFork_Child, once per child even with several
 * FMU libraries) and gives the GIL back.  Only when this runtime started Python: a Python
 * host forks through os.fork, which does all this itself.  glibc drops the handlers of a
 * library when it is unloaded. */

#ifndef _WIN32
static __thread PyGILState_STATE t_fork_gil;
static __thread int t_fork_depth;
/* Python 3.11 creates a thread state under its runtime lock without the GIL (PyGILState_Ensure
 * in a thread that has none): a fork then would leave that lock held in the child.  Every
 * Ensure is a reader of this lock, fork_prepare its writer (writers first, so a stream of
 * calls cannot starve a fork; a reader never holds it across an FMI call, so never twice). */
static pthread_rwlock_t g_fork_lock;
static pthread_once_t g_fork_lock_once = PTHREAD_ONCE_INIT;

static void fork_lock_init(void)
{
    pthread_rwlockattr_t a;
    pthread_rwlockattr_init(&a);
    pthread_rwlockattr_setkind_np(&a, PTHREAD_RWLOCK_PREFER_WRITER_NONRECURSIVE_NP);
    pthread_rwlock_init(&g_fork_lock, &a);
    pthread_rwlockattr_destroy(&a);
}

PyGILState_STATE pyrt_gil_enter(void)
{
    PyGILState_STATE g;
    pthread_once(&g_fork_lock_once, fork_lock_init);
    pthread_rwlock_rdlock(&g_fork_lock);
    g = py.PyGILState_Ensure();
    pthread_rwlock_unlock(&g_fork_lock);
    return g;
}

void pyrt_gil_leave(PyGILState_STATE g)
{
    py.PyGILState_Release(g);
}

static void fork_prepare(void)
{
    if (t_fork_depth++ == 0) {
        pthread_rwlock_wrlock(&g_fork_lock);
        t_fork_gil = py.PyGILState_Ensure();
    }
}

static void fork_parent(void)
{
    if (--t_fork_depth == 0) {
        py.PyGILState_Release(t_fork_gil);
        pthread_rwlock_unlock(&g_fork_lock);
    }
}

/* resolved before any fork (no dlsym in a child of a threaded process) */
static void (*g_after_fork_child)(void);
static PyObject *(*g_sys_get)(const char *);
static int (*g_sys_set)(const char *, PyObject *);

static void fork_child(void)
{
    void (*after)(void) = g_after_fork_child;
    PyObject *(*sys_get)(const char *) = g_sys_get;
    int (*sys_set)(const char *, PyObject *) = g_sys_set;
    if (--t_fork_depth != 0)
        return;
    if (after && sys_get && sys_set) {
        /* the first library's handler in this child does it (a marker holding the child's pid) */
        PyObject *mark = sys_get("_mwip_fmi_forked_pid"), *pid;
        if (!mark || py.PyLong_AsLong(mark) != (long)getpid()) {
            if (py.PyErr_Occurred())
                py.PyErr_Clear();
            after();
            pid = py.PyLong_FromLong((long)getpid());
            if (pid) {
                sys_set("_mwip_fmi_forked_pid", pid);
                py.Py_DecRef(pid);
            }
        }
    }
    py.PyGILState_Release(t_fork_gil);
    fork_lock_init(); /* the child's copy of the lock is held by the parent's writer: a fresh one */
}

static void install_fork_handlers(void)
{
    *(void **)&g_after_fork_child = dlsym(RTLD_DEFAULT, "PyOS_AfterFork_Child");
    *(void **)&g_sys_get = dlsym(RTLD_DEFAULT, "PySys_GetObject");
    *(void **)&g_sys_set = dlsym(RTLD_DEFAULT, "PySys_SetObject");
    pthread_atfork(fork_prepare, fork_parent, fork_child);
}

void pyrt_fork_safety(void)
{
    static pthread_once_t once = PTHREAD_ONCE_INIT;
    PyObject *(*sys_get)(const char *) = (PyObject * (*)(const char *)) dlsym(RTLD_DEFAULT, "PySys_GetObject");
    int (*sys_set)(const char *, PyObject *) = (int (*)(const char *, PyObject *))dlsym(RTLD_DEFAULT, "PySys_SetObject");
    PyGILState_STATE g;
    int ours;
    if (!sys_get || !sys_set)
        return;
    g = pyrt_gil_enter();
    /* a marker in sys: an FMU library loaded after the one that started Python (a reload) knows too */
    ours = sys_get("_mwip_fmi_started_python") != NULL;
    if (!ours && strstr(pyrt_python_text(), "started by this FMU")) {
        sys_set("_mwip_fmi_started_python", py.True);
        ours = 1;
    }
    if (py.PyErr_Occurred())
        py.PyErr_Clear();
    pyrt_gil_leave(g);
    if (ours)
        pthread_once(&once, install_fork_handlers);
}
#else
/* Windows has no fork: the GIL only */
PyGILState_STATE pyrt_gil_enter(void)
{
    return py.PyGILState_Ensure();
}

void pyrt_gil_leave(PyGILState_STATE g)
{
    py.PyGILState_Release(g);
}

void pyrt_fork_safety(void)
{
}
#endif

int pyrt_instance_ready(PyrtSlave *s, void *instance)
{
    if (pyrt_live_add(instance))
        return -1;
    pyrt_fork_safety();
    if (strstr(pyrt_python_text(), "after these failed:")) /* e.g. the building venv was deleted */
        pyrt_message(s, PYRT_WARNING, "%s: %s runs on another Python than the one recorded at build time: %s",
                     s->instance_name, s->fmu, pyrt_python_text());
    return 0;
}

/* ---------------------------------------------------------------------------------- */
/* Value counts: these FMUs have a few dozen variables, so a count beyond PYRT_MAX_VALUES is a
 * host error; refused before anything is allocated or read (a huge count used to crash). */

int pyrt_count_ok(PyrtSlave *s, const char *what, size_t n, const void *vr, const void *values)
{
    if (n > PYRT_MAX_VALUES) {
        pyrt_message(s, PYRT_ERROR, "%s: %s: %zu value references is more than this FMU has (at most %d)",
                     s->instance_name, what, n, PYRT_MAX_VALUES);
        return 0;
    }
    if (n && (!vr || !values)) {
        pyrt_message(s, PYRT_ERROR, "%s: %s: %s is NULL for %zu value references", s->instance_name, what,
                     vr ? "the value array" : "the value reference array", n);
        return 0;
    }
    return 1;
}

int pyrt_call_status(PyrtSlave *s, const char *fmi_name, const char *name, PyObject *args, int if_false)
{
    PyObject *m = pyrt_method(s, name), *r;
    int status;
    if (!m) {
        if (args)
            py.Py_DecRef(args);
        return PYRT_ERROR;
    }
    r = pyrt_call(s, fmi_name, m, args);
    py.Py_DecRef(m);
    if (!r)
        return PYRT_ERROR;
    status = pyrt_status_of(r, if_false);
    py.Py_DecRef(r);
    return status;
}

int pyrt_stop_time(PyrtSlave *s, double *t)
{
    PyObject *v = s->slave ? py.PyObject_GetAttrString(s->slave, "stop_at") : NULL;
    int found = -1;
    if (!v) { /* a slave that never refused a step has no such attribute */
        if (py.PyErr_Occurred())
            py.PyErr_Clear();
        return -1;
    }
    if (v != py.None) {
        double d = py.PyFloat_AsDouble(v);
        if (d == -1.0 && py.PyErr_Occurred()) {
            py.PyErr_Clear(); /* not a number: the caller keeps its own time */
        } else {
            *t = d;
            found = 0;
        }
    }
    py.Py_DecRef(v);
    return found;
}

int pyrt_set_categories(PyrtSlave *s, int loggingOn, size_t n, const char *const categories[])
{
    size_t i;
    for (i = 0; i < s->ncategories; i++)
        free(s->categories[i]);
    free(s->categories);
    s->categories = NULL;
    s->ncategories = 0;
    s->debug = loggingOn;
    if (n > PYRT_MAX_VALUES) {
        pyrt_message(s, PYRT_ERROR, "%s: SetDebugLogging: %zu categories is more than there are (at most %d)",
                     s->instance_name, n, PYRT_MAX_VALUES);
        return PYRT_ERROR;
    }
    if (loggingOn && n > 0 && categories) {
        s->categories = calloc(n, sizeof *s->categories);
        if (!s->categories)
            return PYRT_ERROR;
        for (i = 0; i < n; i++)
            s->categories[s->ncategories++] = strdup(categories[i] ? categories[i] : "");
    }
    return PYRT_OK;
}

static PyObject *vr_list(const unsigned int vr[], size_t n)
{
    PyObject *list = py.PyList_New((Py_ssize_t)n);
    size_t i;
    for (i = 0; list && i < n; i++) {
        PyObject *item = py.PyLong_FromUnsignedLong(vr[i]);
        if (!item) {
            py.Py_DecRef(list);
            return NULL;
        }
        py.PyList_SetItem(list, (Py_ssize_t)i, item);
    }
    return list;
}

/* The (vr list, values) argument tuple, or NULL with the failure logged (no memory). */
static PyObject *list_args(PyrtSlave *s, const char *what, const unsigned int vr[], size_t n, PyObject *values,
                           int nargs)
{
    PyObject *args = py.PyTuple_New(nargs), *list = args ? vr_list(vr, n) : NULL;
    if (!list || (nargs == 2 && !values)) {
        if (py.PyErr_Occurred())
            py.PyErr_Clear();
        pyrt_message(s, PYRT_ERROR, "%s: %s: no memory for %zu values", s->instance_name, what, n);
        if (args)
            py.Py_DecRef(args);
        if (list)
            py.Py_DecRef(list);
        if (values)
            py.Py_DecRef(values);
        return NULL;
    }
    py.PyTuple_SetItem(args, 0, list);
    if (nargs == 2)
        py.PyTuple_SetItem(args, 1, values);
    return args;
}

PyObject *pyrt_get_list(PyrtSlave *s, const char *what, PyObject *m, const unsigned int vr[], size_t n)
{
    PyObject *args = list_args(s, what, vr, n, NULL, 1), *r;
    if (!args)
        return NULL;
    r = pyrt_call(s, what, m, args);
    if (r && py.PyList_Size(r) != (Py_ssize_t)n) {
        if (py.PyErr_Occurred())
            py.PyErr_Clear();
        pyrt_message(s, PYRT_ERROR, "%s: %s: the slave returned no list of %zu values", s->instance_name, what, n);
        py.Py_DecRef(r);
        return NULL;
    }
    return r;
}

int pyrt_set_list(PyrtSlave *s, const char *what, PyObject *m, const unsigned int vr[], size_t n, PyObject *values)
{
    PyObject *args = list_args(s, what, vr, n, values, 2), *r;
    int status;
    if (!args)
        return PYRT_ERROR;
    r = pyrt_call(s, what, m, args);
    if (!r)
        return PYRT_ERROR;
    status = pyrt_status_of(r, PYRT_OK);
    py.Py_DecRef(r);
    return status;
}

/* ---------------------------------------------------------------------------------- */
/* FMU states */

static PyrtState *find(PyrtState *list, const void *handle)
{
    for (; list; list = list->next)
        if ((const void *)list == handle && list->magic == STATE_MAGIC)
            return list;
    return NULL;
}

static PyrtState *add(PyrtState **list, PyObject *obj)
{
    PyrtState *st = calloc(1, sizeof *st);
    if (!st) {
        py.Py_DecRef(obj);
        return NULL;
    }
    st->magic = STATE_MAGIC;
    st->obj = obj;
    st->next = *list;
    *list = st;
    return st;
}

static PyrtState *known(PyrtSlave *s, PyrtState *list, const void *handle, const char *what)
{
    PyrtState *st = find(list, handle);
    if (!st)
        pyrt_message(s, PYRT_ERROR, "%s: %s: not a state of this instance", s->instance_name, what);
    return st;
}

void pyrt_states_clear(PyrtState **list)
{
    PyrtState *st = *list, *next;
    for (; st; st = next) {
        next = st->next;
        py.Py_DecRef(st->obj);
        st->magic = 0;
        free(st);
    }
    *list = NULL;
}

/* slave.<name>(state object) -> a new reference, or NULL (logged). */
static PyObject *call_with_state(PyrtSlave *s, const char *what, const char *name, PyObject *obj)
{
    PyObject *m = pyrt_method(s, name), *args, *r;
    if (!m)
        return NULL;
    args = py.PyTuple_New(1);
    py.Py_IncRef(obj);
    py.PyTuple_SetItem(args, 0, obj);
    r = pyrt_call(s, what, m, args);
    py.Py_DecRef(m);
    return r;
}

int pyrt_state_get(PyrtSlave *s, PyrtState **list, void **handle, const char *what)
{
    PyObject *m, *r;
    PyrtState *st;
    if (!handle)
        return PYRT_ERROR;
    m = pyrt_method(s, "_get_fmu_state");
    r = m ? pyrt_call(s, what, m, NULL) : NULL;
    if (m)
        py.Py_DecRef(m);
    if (!r)
        return PYRT_ERROR;
    st = *handle ? find(*list, *handle) : NULL;
    if (st) { /* the host passes a state to overwrite */
        py.Py_DecRef(st->obj);
        st->obj = r;
    } else {
        st = add(list, r);
    }
    *handle = st;
    return st ? PYRT_OK : PYRT_ERROR;
}

int pyrt_state_set(PyrtSlave *s, PyrtState *list, const void *handle, const char *what)
{
    PyrtState *st = known(s, list, handle, what);
    PyObject *r = st ? call_with_state(s, what, "_set_fmu_state", st->obj) : NULL;
    int status = r ? pyrt_status_of(r, PYRT_OK) : PYRT_ERROR;
    if (r)
        py.Py_DecRef(r);
    return status;
}

int pyrt_state_free(PyrtSlave *s, PyrtState **list, void **handle, const char *what)
{
    PyrtState **p, *st;
    if (!handle || !*handle)
        return PYRT_OK;
    for (p = list; *p; p = &(*p)->next)
        if ((void *)*p == *handle) {
            st = *p;
            *p = st->next;
            py.Py_DecRef(st->obj);
            st->magic = 0;
            free(st);
            *handle = NULL;
            return PYRT_OK;
        }
    pyrt_message(s, PYRT_ERROR, "%s: %s: not a state of this instance", s->instance_name, what);
    return PYRT_ERROR;
}

/* The serialized bytes of a state: bytes object b with data/n set, or NULL (logged). */
static PyObject *state_bytes(PyrtSlave *s, PyrtState *list, const void *handle, const char *what, char **data,
                             Py_ssize_t *n)
{
    PyrtState *st = known(s, list, handle, what);
    PyObject *b = st ? call_with_state(s, what, "_fmu_state_to_bytes", st->obj) : NULL;
    if (b && py.PyBytes_AsStringAndSize(b, data, n) != 0) {
        pyrt_log_exception(s, what);
        py.Py_DecRef(b);
        return NULL;
    }
    return b;
}

int pyrt_state_size(PyrtSlave *s, PyrtState *list, const void *handle, size_t *size, const char *what)
{
    char *data;
    Py_ssize_t n = 0;
    PyObject *b = size ? state_bytes(s, list, handle, what, &data, &n) : NULL;
    if (!b)
        return PYRT_ERROR;
    *size = (size_t)n;
    py.Py_DecRef(b);
    return PYRT_OK;
}

int pyrt_state_serialize(PyrtSlave *s, PyrtState *list, const void *handle, char *bytes, size_t size,
                         const char *what)
{
    char *data;
    Py_ssize_t n = 0;
    int status = PYRT_OK;
    PyObject *b = bytes ? state_bytes(s, list, handle, what, &data, &n) : NULL;
    if (!b)
        return PYRT_ERROR;
    if ((size_t)n != size) {
        pyrt_message(s, PYRT_ERROR, "%s: %s: the state has %zd bytes, not %zu", s->instance_name, what, n, size);
        status = PYRT_ERROR;
    } else {
        memcpy(bytes, data, size);
    }
    py.Py_DecRef(b);
    return status;
}

int pyrt_state_deserialize(PyrtSlave *s, PyrtState **list, const char *bytes, size_t size, void **handle,
                           const char *what)
{
    PyObject *m, *args, *r;
    PyrtState *st;
    if (!handle || (!bytes && size))
        return PYRT_ERROR;
    m = pyrt_method(s, "_fmu_state_from_bytes");
    if (!m)
        return PYRT_ERROR;
    args = py.PyTuple_New(1);
    py.PyTuple_SetItem(args, 0, py.PyBytes_FromStringAndSize(bytes, (Py_ssize_t)size));
    r = pyrt_call(s, what, m, args);
    py.Py_DecRef(m);
    if (!r)
        return PYRT_ERROR;
    st = add(list, r);
    *handle = st;
    return st ? PYRT_OK : PYRT_ERROR;
}
